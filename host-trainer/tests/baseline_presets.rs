//! The published baselines' presets: `--actor pop-san|mdc-san|ilc-san` resolve to the papers'
//! architectures, pop-SAN is the CLIF network exactly, the flags override single choices, and the
//! sweep knows every preset by name.

use host_trainer::config::{ActorKind, ConfigError, TargetKind, TrainConfig};
use host_trainer::learner::{env_shape, spiking_actor};
use host_trainer::method::Method;
use host_trainer::spiking::IntraConnections;
use snn_core::neuron::DnThetaUSign;
use snn_core::{Decoder, Encoder, NeuronKind};
use std::process::Command;

const IDP: &str = "InvertedDoublePendulum-v4";

fn resolve(toml: &str) -> Result<TrainConfig, ConfigError> {
    TrainConfig::resolve(None, &toml::from_str(toml).unwrap())
}

#[test]
fn presets_resolve_to_the_published_architectures() {
    for (actor, neuron, encoder, decoder, intra, sign) in [
        (
            "pop-san",
            NeuronKind::Clif,
            Encoder::Spike,
            Decoder::Rate,
            IntraConnections::None,
            DnThetaUSign::Plus,
        ),
        (
            "mdc-san",
            NeuronKind::Dn,
            Encoder::Current,
            Decoder::Rate,
            IntraConnections::None,
            DnThetaUSign::Minus,
        ),
        (
            "ilc-san",
            NeuronKind::Clif,
            Encoder::Spike,
            Decoder::LastMem,
            IntraConnections::Full,
            DnThetaUSign::Plus,
        ),
    ] {
        for target in ["polyak", "proxy"] {
            let cfg = resolve(&format!("actor = \"{actor}\"\ntarget = \"{target}\"")).unwrap();
            assert_eq!(cfg.actor.neuron(), Some(neuron), "{actor}");
            assert_eq!(
                (cfg.encoder, cfg.decoder, cfg.intra, cfg.dn_theta_u_sign),
                (encoder, decoder, intra, sign),
                "{actor}"
            );
            let method = cfg.method();
            let want = if target == "proxy" {
                format!("pt-{actor}")
            } else {
                actor.to_string()
            };
            assert_eq!(method, want);
            assert!(cfg.out.to_string_lossy().contains(&want), "{:?}", cfg.out);
            // The proxy's size and learning rate follow the preset's neuron (paper Table 5).
            let plain = TrainConfig::paper(
                IDP,
                match neuron {
                    NeuronKind::Clif => ActorKind::Clif,
                    _ => ActorKind::Dn,
                },
                cfg.target,
            );
            assert_eq!(
                (&cfg.proxy_hidden, cfg.proxy_lr),
                (&plain.proxy_hidden, plain.proxy_lr)
            );
        }
    }
}

#[test]
fn pop_san_is_the_clif_network_exactly() {
    for target in [TargetKind::Polyak, TargetKind::Proxy] {
        let pop = TrainConfig::paper(IDP, ActorKind::PopSan, target);
        let clif = TrainConfig::paper(IDP, ActorKind::Clif, target);
        let shape = env_shape(&pop).unwrap();
        let (a, b) = (
            spiking_actor(&pop, &shape).unwrap(),
            spiking_actor(&clif, &shape).unwrap(),
        );
        assert_eq!(a.config, b.config);
        assert_eq!(a.params.values, b.params.values);
        // Everything but the name is the same run.
        assert_eq!(
            TrainConfig {
                actor: ActorKind::Clif,
                out: clif.out.clone(),
                ..pop
            },
            clif
        );
    }
}

#[test]
fn single_choices_override_a_preset_and_bad_ones_are_refused() {
    let cfg = resolve("actor = \"ilc-san\"\ndecoder = \"MaxMem\"\nintra = \"no-self\"").unwrap();
    assert_eq!(
        (cfg.decoder, cfg.intra),
        (Decoder::MaxMem, IntraConnections::NoSelf)
    );
    let cfg = resolve("actor = \"ilc-san\"\nmem_decay = 0.5").unwrap();
    assert_eq!(cfg.mem_decay, 0.5);
    let err = resolve("actor = \"pop-san\"\nmem_decay = 0.5").unwrap_err();
    assert!(err.to_string().contains("membrane decoders"), "{err}");
    let err = resolve("actor = \"ilc-san\"\nmem_decay = 1.5").unwrap_err();
    assert!(err.to_string().contains("mem_decay"), "{err}");
    // A configuration written before the baselines (no architecture keys) is PopSAN's, and keeps
    // its folder name: the new keys are left out of the file when they have their defaults.
    let lif = TrainConfig::paper(IDP, ActorKind::Lif, TargetKind::Proxy);
    let text = toml::to_string(&lif).unwrap();
    for key in ["encoder", "decoder", "mem_decay", "intra ="] {
        assert!(
            !text.contains(key),
            "{key} written for a PopSAN config:\n{text}"
        );
    }
    let back: TrainConfig = toml::from_str(&text).unwrap();
    assert_eq!(back, lif);
}

#[test]
fn every_preset_is_a_sweep_method() {
    for m in Method::ALL {
        assert_eq!(Method::from_name(m.name()), Some(m));
        let (actor, target) = m.preset();
        assert_eq!(Method::of(actor, target), m);
    }
    for name in [
        "pop-san",
        "mdc-san",
        "ilc-san",
        "pt-pop-san",
        "pt-mdc-san",
        "pt-ilc-san",
    ] {
        assert!(Method::from_name(name).is_some(), "{name}");
    }
}

#[test]
fn the_published_recipe_sets_the_popsan_optimiser_and_flags_override_it() {
    let dir = std::env::temp_dir().join(format!("ht-recipe-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    for (extra, actor_lr) in [(None, 1e-4f64), (Some("5e-4"), 5e-4)] {
        let out = dir.join(format!("run-{actor_lr}"));
        let mut args = vec![
            "train",
            "--actor",
            "mdc-san",
            "--recipe",
            "published",
            "--steps",
            "1",
            "--start-steps",
            "1",
            "--eval-episodes",
            "1",
            "--no-progress",
            "--out",
        ];
        let out_s = out.to_string_lossy().into_owned();
        args.push(&out_s);
        if let Some(lr) = extra {
            args.extend(["--actor-lr", lr]);
        }
        let run = Command::new(env!("CARGO_BIN_EXE_host-trainer"))
            .args(&args)
            .output()
            .unwrap();
        assert!(
            run.status.success(),
            "{}",
            String::from_utf8_lossy(&run.stderr)
        );
        let cfg: toml::Table =
            toml::from_str(&std::fs::read_to_string(out.join("config.toml")).unwrap()).unwrap();
        let float = |v: &toml::Value| v.as_float().unwrap();
        assert!((float(&cfg["actor_lr"]) - actor_lr).abs() < 1e-9);
        assert!((float(&cfg["critic_lr"]) - 1e-3).abs() < 1e-9);
        assert_eq!(cfg["td3"]["batch_size"].as_integer(), Some(100));
        assert_eq!(cfg["encoder"].as_str(), Some("Current"));
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
