//! Running the `tactile` binary the way a user does, for the CLI tests.

use std::process::{Command, Output};

/// Runs `tactile ARGS...` and waits for it.
pub fn tactile(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_tactile"))
        .args(args)
        .output()
        .expect("run tactile")
}

/// Its stdout, after asserting it succeeded (showing its stderr if not).
pub fn ok(out: &Output) -> String {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout.clone()).unwrap()
}
