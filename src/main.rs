use std::process::ExitCode;

mod cli;

fn main() -> ExitCode {
    match cli::run() {
        Ok(code) => code,
        Err(failure) => {
            // Every message carries its causes: printed once each.
            eprintln!("error: {}", failure.error);
            failure.exit_code()
        }
    }
}
