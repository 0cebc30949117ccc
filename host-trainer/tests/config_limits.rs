//! A configuration that no controller could run is refused before training, naming the limit.

use host_trainer::config::{ConfigError, TrainConfig};

fn resolve(toml: &str) -> Result<TrainConfig, ConfigError> {
    TrainConfig::resolve(None, &toml::from_str(toml).unwrap())
}

#[test]
fn deployable_defaults_pass() {
    for env in ["InvertedDoublePendulum-v4", "Hopper-v4", "Ant-v4"] {
        for actor in ["lif", "clif", "dn", "ann"] {
            let cfg = resolve(&format!("env = \"{env}\"\nactor = \"{actor}\""));
            assert!(cfg.is_ok(), "{env} {actor}: {}", cfg.unwrap_err());
        }
    }
}

#[test]
fn limits_are_named_before_a_run_starts() {
    for (overrides, want) in [
        (
            "env = \"Hopper-v4\"\nsnn_hidden = [256, 2048]",
            "hil_link::WORKSPACE_WIDTH",
        ),
        (
            "env = \"Hopper-v4\"\nsnn_hidden = [64, 64, 64, 64, 64, 64, 64]",
            "snn_core::model::MAX_HIDDEN",
        ),
        (
            "env = \"Hopper-v4\"\ntimesteps = 300",
            "snn_core::model::MAX_TIMESTEPS",
        ),
        (
            "env = \"Hopper-v4\"\nenc_pop = 65",
            "snn_core::model::MAX_POP",
        ),
        (
            "env = \"Ant-v4\"\nactor = \"dn\"\nsnn_hidden = [1024, 1024, 1024]",
            "hil_link::WORKSPACE_STATE",
        ),
    ] {
        let err = resolve(overrides).unwrap_err();
        assert!(
            matches!(err, ConfigError::Undeployable { .. }),
            "{overrides}: {err}"
        );
        assert!(err.to_string().contains(want), "{overrides}: {err}");
    }
    // The ANN actor is not deployed, so the spiking limits do not apply to it.
    assert!(resolve("env = \"Hopper-v4\"\nactor = \"ann\"\nsnn_hidden = [4096]").is_ok());
}

#[test]
fn an_unknown_task_is_refused() {
    let err = resolve("env = \"Hopper-v5\"").unwrap_err().to_string();
    assert!(
        err.contains("Hopper-v5") && err.contains("Walker2d-v4"),
        "{err}"
    );
}
