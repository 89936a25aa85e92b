//! `ibvsd run` refuses run lengths that are not one (issue 16 papercut):
//! `--iterations 0` and `--duration 0` used to print a table of `NaN ms`
//! with rc 0, `--duration -1` was read as a flag, and `=-1` / `nan` gave
//! rc 1 where every other usage error gives 2.

use std::process::Command;

#[test]
fn bad_run_lengths_are_usage_errors_naming_the_flag() {
    for args in [
        &["--iterations", "0"][..],
        &["--duration", "0"],
        &["--duration", "-1"],
        &["--duration=-1"],
        &["--duration", "nan"],
        &["--duration", "inf"],
        &["--duration", "soon"],
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_ibvsd"))
            .args(["run", "--sim", "--lockstep"])
            .args(args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        let flag = args[0].split('=').next().unwrap();
        assert!(
            err.contains(flag) && !err.contains("panicked"),
            "{args:?}: {err}"
        );
        assert!(out.stdout.is_empty(), "{args:?}: a table was printed");
    }
}
