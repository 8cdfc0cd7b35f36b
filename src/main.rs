fn main() -> std::process::ExitCode {
    crane_rl::cli::main()
}
