//! `crane-rl play --render`: pictures of an episode, refused arguments, same bytes twice.

mod common;
use common::{crane_rl, stderr, tmp};

/// The GIF's size and its number of frames, as the gif crate's decoder reads them.
fn gif_summary(bytes: &[u8]) -> (u16, u16, usize) {
    let mut d = gif::DecodeOptions::new().read_info(bytes).expect("a GIF");
    let (w, h) = (d.width(), d.height());
    let mut frames = 0;
    while d.read_next_frame().expect("a whole frame").is_some() {
        frames += 1;
    }
    (w, h, frames)
}

#[test]
fn lunar_heuristic_renders_a_600_by_400_gif_the_same_twice() {
    let dir = tmp("lunar");
    let (a, b) = (dir.join("a.gif"), dir.join("b.gif"));
    for path in [&a, &b] {
        let o = crane_rl(&[
            "play",
            "--env",
            "lunar",
            "--policy",
            "heuristic",
            "--episodes",
            "2",
            "--seed",
            "3",
            "--render",
            path.to_str().unwrap(),
            "--render-every",
            "10",
            "--render-episode",
            "1",
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let bytes = std::fs::read(&a).unwrap();
    assert_eq!(
        bytes,
        std::fs::read(&b).unwrap(),
        "same episode, same bytes"
    );
    let (w, h, frames) = gif_summary(&bytes);
    assert_eq!((w, h), (600, 400), "Gymnasium's viewport");
    // Episode 1 is seed 4; every 10th of its states plus the last.
    let o = crane_rl(&[
        "play",
        "--env",
        "lunar",
        "--policy",
        "heuristic",
        "--episodes",
        "1",
        "--seed",
        "4",
        "--format",
        "csv",
    ]);
    let row = String::from_utf8_lossy(&o.stdout)
        .lines()
        .nth(1)
        .unwrap()
        .to_string();
    let length: usize = row.split(',').nth(2).unwrap().parse().unwrap();
    let states = length + 1;
    assert_eq!(
        frames,
        states.div_ceil(10) + usize::from(!(states - 1).is_multiple_of(10))
    );
}

#[test]
fn crane_scripted_renders_gif_svg_and_png() {
    let dir = tmp("crane");
    for name in ["c.gif", "c.svg", "c.png"] {
        let path = dir.join(name);
        let o = crane_rl(&[
            "play",
            "--env",
            "crane",
            "--policy",
            "scripted",
            "--episodes",
            "1",
            "--seed",
            "2",
            "--render",
            path.to_str().unwrap(),
            "--render-every",
            "20",
        ]);
        assert!(o.status.success(), "{name}: {}", stderr(&o));
        let bytes = std::fs::read(&path).unwrap();
        match name {
            "c.gif" => assert_eq!(gif_summary(&bytes).0, 1000),
            "c.svg" => {
                let text = String::from_utf8(bytes).unwrap();
                assert!(text.starts_with("<svg") && text.trim_end().ends_with("</svg>"));
            }
            _ => assert_eq!(&bytes[1..4], b"PNG"),
        }
    }
}

#[test]
fn bad_render_arguments_are_refused_with_one_line_and_nothing_written() {
    let dir = tmp("bad");
    let trace = dir.join("trace.csv");
    let missing = dir.join("no-such-folder").join("x.gif");
    let folder = dir.join("a-folder.gif");
    std::fs::create_dir_all(&folder).unwrap();
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec!["--render".into(), dir.join("x.bmp").display().to_string()],
            "unknown picture format",
        ),
        (
            vec!["--render".into(), missing.display().to_string()],
            "no folder",
        ),
        (
            vec!["--render".into(), folder.display().to_string()],
            "is a folder",
        ),
        (
            vec![
                "--render".into(),
                dir.join("x.gif").display().to_string(),
                "--render-every".into(),
                "0".into(),
            ],
            "--render-every must be at least 1",
        ),
        (
            vec![
                "--render".into(),
                dir.join("x.gif").display().to_string(),
                "--render-episode".into(),
                "3".into(),
            ],
            "--render-episode 3",
        ),
    ];
    for env in ["lunar", "crane"] {
        for (extra, expect) in &cases {
            let mut args = vec![
                "play",
                "--env",
                env,
                "--episodes",
                "2",
                "--trace",
                trace.to_str().unwrap(),
            ];
            args.extend(extra.iter().map(String::as_str));
            let o = crane_rl(&args);
            assert_eq!(o.status.code(), Some(2), "{env} {extra:?}: {}", stderr(&o));
            let err = stderr(&o);
            assert_eq!(err.lines().count(), 1, "{err}");
            assert!(err.contains(expect), "{env} {extra:?}: {err}");
            assert!(
                o.stdout.is_empty(),
                "{env} {extra:?}: printed before refusing"
            );
        }
    }
    let mut left: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    left.sort();
    assert_eq!(left, ["a-folder.gif"], "nothing written");
}
