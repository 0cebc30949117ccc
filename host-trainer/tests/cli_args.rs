//! The `host-trainer` command line refuses bad values at parse time and lists the choices.

use std::process::Command;

fn run(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_host-trainer"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn enum_flags_fail_at_parse_time_with_their_choices() {
    for (flag, choices) in [
        ("--proxy-loss", ["mean", "sum-over-actions"]),
        ("--dn-theta-u-sign", ["plus", "minus"]),
        ("--reset-grad", ["through", "detached"]),
        ("--encoder", ["spike", "current"]),
        ("--decoder", ["rate", "last-mem"]),
        ("--intra", ["full", "no-bias"]),
        ("--recipe", ["pt", "published"]),
        ("--actor", ["pop-san", "ilc-san"]),
    ] {
        let (ok, err) = run(&["train", flag, "bogus"]);
        assert!(!ok, "{flag} bogus was accepted");
        assert!(err.contains("invalid value 'bogus'"), "{flag}: {err}");
        for c in choices {
            assert!(err.contains(c), "{flag}: choice {c} not listed in {err}");
        }
    }
}

#[test]
fn help_lists_the_choices() {
    let out = Command::new(env!("CARGO_BIN_EXE_host-trainer"))
        .args(["train", "--help"])
        .output()
        .unwrap();
    let help = String::from_utf8_lossy(&out.stdout);
    for c in ["sum-over-actions", "detached", "minus"] {
        assert!(help.contains(c), "--help does not list {c}");
    }
}
