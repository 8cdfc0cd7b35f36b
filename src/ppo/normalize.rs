//! Running observation normalisation and reward scaling, as SB3's `VecNormalize` does them.

/// Running mean and variance (Chan et al.'s parallel update), starting from count 1e-4.
#[derive(Clone, Debug, PartialEq)]
pub struct RunningMeanStd {
    pub mean: Vec<f64>,
    pub var: Vec<f64>,
    pub count: f64,
}

impl RunningMeanStd {
    pub fn new(dim: usize) -> Self {
        RunningMeanStd {
            mean: vec![0.0; dim],
            var: vec![1.0; dim],
            count: 1e-4,
        }
    }

    /// Folds in a batch of rows, `x.len() = rows × dim`.
    pub fn update(&mut self, x: &[f32]) {
        let d = self.mean.len();
        let n = (x.len() / d) as f64;
        if n == 0.0 {
            return;
        }
        for j in 0..d {
            let col = x.iter().skip(j).step_by(d).map(|&v| v as f64);
            let bm = col.clone().sum::<f64>() / n;
            let bv = col.map(|v| (v - bm) * (v - bm)).sum::<f64>() / n;
            let delta = bm - self.mean[j];
            let tot = self.count + n;
            let m2 = self.var[j] * self.count + bv * n + delta * delta * self.count * n / tot;
            self.mean[j] += delta * n / tot;
            self.var[j] = m2 / tot;
        }
        self.count += n;
    }
}

/// `clip((obs - mean) / sqrt(var + 1e-8), ±10)`; `None` passes observations through.
#[derive(Clone, Debug, PartialEq)]
pub struct ObsNormalizer {
    pub rms: Option<RunningMeanStd>,
}

impl ObsNormalizer {
    pub fn new(enabled: bool, dim: usize) -> Self {
        ObsNormalizer {
            rms: enabled.then(|| RunningMeanStd::new(dim)),
        }
    }

    /// Normalises rows in place, first folding them into the statistics if `update`.
    pub fn apply(&mut self, x: &mut [f32], update: bool) {
        let Some(rms) = self.rms.as_mut() else { return };
        if update {
            rms.update(x);
        }
        self.normalize(x);
    }

    /// Normalises without updating (evaluation, bootstrap observations).
    pub fn normalize(&self, x: &mut [f32]) {
        if let Some(rms) = &self.rms {
            let d = rms.mean.len();
            for (i, v) in x.iter_mut().enumerate() {
                let j = i % d;
                let z = (*v as f64 - rms.mean[j]) / (rms.var[j] + 1e-8).sqrt();
                *v = z.clamp(-10.0, 10.0) as f32;
            }
        }
    }
}

/// Divides rewards by the running standard deviation of the discounted return, clipped to
/// ±10 (SB3's `norm_reward`); `None` passes rewards through.
#[derive(Clone, Debug, PartialEq)]
pub struct RewardScaler {
    pub rms: Option<RunningMeanStd>,
    /// The discounted return accumulated so far in each env's episode.
    pub returns: Vec<f64>,
    pub gamma: f64,
}

impl RewardScaler {
    pub fn new(enabled: bool, n_envs: usize, gamma: f64) -> Self {
        RewardScaler {
            rms: enabled.then(|| RunningMeanStd::new(1)),
            returns: vec![0.0; n_envs],
            gamma,
        }
    }

    /// Scales one step's rewards in place; `dones[i]` resets env i's return afterwards.
    pub fn apply(&mut self, rewards: &mut [f32], dones: &[bool]) {
        let Some(rms) = self.rms.as_mut() else { return };
        for (ret, &r) in self.returns.iter_mut().zip(rewards.iter()) {
            *ret = *ret * self.gamma + r as f64;
        }
        let rets: Vec<f32> = self.returns.iter().map(|&v| v as f32).collect();
        rms.update(&rets);
        let scale = (rms.var[0] + 1e-8).sqrt();
        for (r, (ret, &d)) in rewards.iter_mut().zip(self.returns.iter_mut().zip(dones)) {
            *r = (*r as f64 / scale).clamp(-10.0, 10.0) as f32;
            if d {
                *ret = 0.0;
            }
        }
    }
}

/// What a run normalises with, carried from rollout to rollout: the observations' running
/// statistics and the rewards' scaler.
#[derive(Clone, Debug, PartialEq)]
pub struct Normalizers {
    pub obs: ObsNormalizer,
    pub reward: RewardScaler,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn running_moments_match_the_batch_moments() {
        let mut rms = RunningMeanStd::new(2);
        let data: Vec<f32> = (0..1000).map(|i| ((i * 37 % 101) as f32) * 0.1).collect();
        for chunk in data.chunks(30) {
            rms.update(chunk);
        }
        for j in 0..2 {
            let col: Vec<f64> = data.iter().skip(j).step_by(2).map(|&v| v as f64).collect();
            let m = col.iter().sum::<f64>() / col.len() as f64;
            let v = col.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / col.len() as f64;
            // The prior (count 1e-4 at mean 0) shifts the mean by about 1e-4 · m / n.
            assert!(
                (rms.mean[j] - m).abs() < 1e-5,
                "mean {} vs {m}",
                rms.mean[j]
            );
            assert!(
                (rms.var[j] - v).abs() < 1e-3 * v,
                "var {} vs {v}",
                rms.var[j]
            );
        }
    }

    #[test]
    fn normalised_observations_have_unit_scale_and_are_clipped() {
        let mut n = ObsNormalizer::new(true, 1);
        let mut x: Vec<f32> = (0..10_000)
            .map(|i| 5.0 + 3.0 * ((i % 7) as f32 - 3.0))
            .collect();
        n.apply(&mut x, true);
        let m = x.iter().map(|&v| v as f64).sum::<f64>() / x.len() as f64;
        let v = x.iter().map(|&v| (v as f64 - m).powi(2)).sum::<f64>() / x.len() as f64;
        assert!(m.abs() < 1e-3 && (v - 1.0).abs() < 1e-3, "{m} {v}");
        let mut far = [1e6f32];
        n.normalize(&mut far);
        assert_eq!(far[0], 10.0);
        let mut off = ObsNormalizer::new(false, 1);
        let mut y = [3.5f32];
        off.apply(&mut y, true);
        assert_eq!(y[0], 3.5);
    }

    #[test]
    fn rewards_are_divided_by_the_running_return_std() {
        // SB3's VecNormalize by hand (γ = 0.99, prior count 1e-4 at mean 0, var 1):
        // step 1: returns [1, 2]; batch mean 1.5, var 0.25 → var = (1e-4 + 0.5 + 2.25·1e-4·2
        // / 2.0001) / 2.0001 = 0.2501499869; rewards / √(var + 1e-8).
        let mut s = RewardScaler::new(true, 2, 0.99);
        let mut r = [1.0f32, 2.0];
        s.apply(&mut r, &[true, false]);
        assert!(
            (r[0] - 1.999_400_3).abs() < 1e-5 && (r[1] - 3.998_800_6).abs() < 1e-5,
            "{r:?}"
        );
        // Env 0's return restarts at its episode end, env 1's goes on: returns [0.5, 2.48],
        // var 0.6151404957, so a reward of 0.5 becomes 0.6375039 in both.
        assert_eq!(s.returns[0], 0.0);
        let mut r = [0.5f32, 0.5];
        s.apply(&mut r, &[false, false]);
        assert!((s.returns[1] - 2.48).abs() < 1e-6);
        assert!(r.iter().all(|v| (v - 0.637_503_9).abs() < 1e-5), "{r:?}");
        // A first reward of 1e6: var ≈ 1e-4·1e12 / 1.0001² ≈ 1e8, so 1e6 / 1e4 = 100 → 10.
        let mut fresh = RewardScaler::new(true, 1, 0.99);
        let mut big = [1e6f32];
        fresh.apply(&mut big, &[false]);
        assert_eq!(big, [10.0]);
    }
}
