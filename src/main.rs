/// mimalloc instead of glibc's malloc: candle allocates every op's output, and on PPO's
/// minibatches glibc's malloc, free and consolidation were 9% of a crane-kumaraswamy run.
#[global_allocator]
static ALLOC: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> std::process::ExitCode {
    crane_rl::cli::main()
}
