//! The env API beyond bit-exactness: errors, dimensions, reset noise statistics, time limit.

use mujoco_tasks::{self as env, Env, EnvError, EnvOptions};

/// What each env must look like.
struct Spec {
    name: &'static str,
    obs_dim: usize,
    act_dim: usize,
    nq: usize,
    nv: usize,
    dt: f64,
    /// Default reset noise scale.
    noise: f64,
    /// qvel noise is scale·N(0, 1) rather than U(-scale, scale).
    normal_qvel: bool,
}

const fn spec(
    name: &'static str,
    dims: [usize; 4],
    dt: f64,
    noise: f64,
    normal_qvel: bool,
) -> Spec {
    let [obs_dim, act_dim, nq, nv] = dims;
    Spec {
        name,
        obs_dim,
        act_dim,
        nq,
        nv,
        dt,
        noise,
        normal_qvel,
    }
}

const SPECS: [Spec; 5] = [
    spec("InvertedDoublePendulum-v4", [11, 1, 3, 3], 0.05, 0.1, true),
    spec("Hopper-v4", [11, 3, 6, 6], 0.008, 5e-3, false),
    spec("Walker2d-v4", [17, 6, 9, 9], 0.008, 5e-3, false),
    spec("HalfCheetah-v4", [17, 6, 9, 9], 0.05, 0.1, true),
    spec("Ant-v4", [27, 8, 15, 14], 0.05, 0.1, true),
];

fn make(name: &str) -> Box<dyn Env> {
    env::make(name).unwrap()
}

#[test]
fn dimensions_and_bounds() {
    for Spec {
        name,
        obs_dim,
        act_dim,
        nq,
        nv,
        dt,
        ..
    } in SPECS
    {
        let mut e = make(name);
        assert_eq!(e.name(), name);
        assert_eq!((e.obs_dim(), e.action_dim()), (obs_dim, act_dim), "{name}");
        assert_eq!(e.action_low(), vec![-1.0f32; act_dim].as_slice());
        assert_eq!(e.action_high(), vec![1.0f32; act_dim].as_slice());
        assert!(
            e.obs_low().iter().all(|&l| l == f64::NEG_INFINITY) && e.obs_low().len() == obs_dim
        );
        assert!(e.obs_high().iter().all(|&h| h == f64::INFINITY) && e.obs_high().len() == obs_dim);
        assert!((e.dt() - dt).abs() < 1e-15, "{name}: dt {}", e.dt());
        assert_eq!(e.max_episode_steps(), 1000);
        let obs = e.reset(Some(0));
        assert_eq!(obs.len(), obs_dim);
        assert_eq!((e.qpos().len(), e.qvel().len()), (nq, nv));
        let r = e.step(&vec![0.0; act_dim]).unwrap();
        assert_eq!(r.obs.len(), obs_dim);
        assert_eq!(r.obs, e.obs());
        let mut f32_obs = vec![0.0f32; obs_dim];
        e.write_obs_f32(&mut f32_obs);
        assert_eq!(f32_obs, r.obs_f32());
        assert_eq!(e.elapsed_steps(), 1);
    }
    let ant = env::make_with(
        "Ant-v4",
        &EnvOptions {
            use_contact_forces: true,
            ..Default::default()
        },
    );
    assert_eq!(ant.unwrap().obs_dim(), 111);
}

#[test]
fn unknown_name_lists_valid_names() {
    let err = env::make("Hopper-v5").err().unwrap();
    assert_eq!(
        err,
        EnvError::UnknownEnv {
            name: "Hopper-v5".into()
        }
    );
    let msg = err.to_string();
    for name in env::ENV_NAMES {
        assert!(msg.contains(name), "{msg}");
    }
}

#[test]
fn bad_actions_are_errors_and_leave_the_state_alone() {
    let mut e = make("Hopper-v4");
    assert_eq!(
        e.step(&[0.0; 3]).unwrap_err(),
        EnvError::ResetNeeded("Hopper-v4")
    );
    e.reset(Some(3));
    let (qpos, qvel) = (e.qpos().to_vec(), e.qvel().to_vec());
    let err = e.step(&[0.0, f32::NAN, 0.0]).unwrap_err();
    assert!(
        matches!(err, EnvError::NonFiniteAction { index: 1, .. }),
        "{err}"
    );
    let err = e.step(&[0.0, 0.0, f32::NEG_INFINITY]).unwrap_err();
    assert!(
        matches!(err, EnvError::NonFiniteAction { index: 2, .. }),
        "{err}"
    );
    assert_eq!(
        e.step(&[0.0; 4]).unwrap_err(),
        EnvError::ActionLength {
            env: "Hopper-v4",
            expected: 3,
            got: 4
        }
    );
    assert!(matches!(
        e.step(&[]).unwrap_err(),
        EnvError::ActionLength { got: 0, .. }
    ));
    assert_eq!((e.qpos(), e.qvel()), (qpos.as_slice(), qvel.as_slice()));
    assert_eq!(e.elapsed_steps(), 0);
    assert!(e.step(&[0.5; 3]).is_ok());
}

#[test]
fn bad_states_and_options_are_errors() {
    let mut e = make("Walker2d-v4");
    assert!(matches!(
        e.set_state(&[0.0; 8], &[0.0; 9]).unwrap_err(),
        EnvError::StateLength {
            field: "qpos",
            expected: 9,
            got: 8,
            ..
        }
    ));
    let mut qvel = [0.0; 9];
    qvel[4] = f64::NAN;
    assert!(matches!(
        e.set_state(&[0.0; 9], &qvel).unwrap_err(),
        EnvError::NonFiniteState {
            field: "qvel",
            index: 4,
            ..
        }
    ));
    let contact = EnvOptions {
        use_contact_forces: true,
        ..Default::default()
    };
    assert!(matches!(
        env::make_with("Hopper-v4", &contact).err().unwrap(),
        EnvError::UnsupportedOption {
            option: "use_contact_forces",
            ..
        }
    ));
    let noterm = EnvOptions {
        terminate_when_unhealthy: false,
        ..Default::default()
    };
    for name in ["HalfCheetah-v4", "InvertedDoublePendulum-v4"] {
        assert!(matches!(
            env::make_with(name, &noterm).err().unwrap(),
            EnvError::UnsupportedOption {
                option: "terminate_when_unhealthy",
                ..
            }
        ));
    }
    for bad in [-1e-3, f64::NAN, f64::INFINITY] {
        let options = EnvOptions {
            reset_noise_scale: Some(bad),
            ..Default::default()
        };
        assert!(matches!(
            env::make_with("Ant-v4", &options).err().unwrap(),
            EnvError::InvalidNoiseScale(_)
        ));
    }
}

#[test]
fn fixed_seed_is_reproducible() {
    for Spec { name, .. } in SPECS {
        let (mut a, mut b) = (make(name), make(name));
        assert_eq!(a.reset(Some(42)), b.reset(Some(42)), "{name}");
        // Unseeded resets continue the seeded stream.
        assert_eq!(a.reset(None), b.reset(None), "{name}");
        let first = a.reset(Some(7));
        assert_ne!(first, a.reset(Some(8)), "{name}");
        assert_eq!(first, a.reset(Some(7)), "{name}");
        assert_ne!(first, a.reset(None), "{name}");
    }
}

fn mean_std(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let mean = x.iter().sum::<f64>() / n;
    (
        mean,
        (x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt(),
    )
}

/// Checks samples of U(-s, s) (std s/√3) or s·N(0, 1) (std s); 5σ bounds on the mean, 4% on the std.
fn check_noise(what: &str, samples: &[f64], scale: f64, normal: bool) {
    let (mean, std) = mean_std(samples);
    let want_std = if normal { scale } else { scale / 3f64.sqrt() };
    let n = samples.len() as f64;
    assert!(
        mean.abs() < 5.0 * want_std / n.sqrt(),
        "{what}: mean {mean}"
    );
    assert!(
        (std / want_std - 1.0).abs() < 0.04,
        "{what}: std {std}, expected {want_std}"
    );
    let max = samples.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    if normal {
        // 6σ is not reached in this many draws, but a scale bug would show.
        assert!(
            max < 6.0 * scale && max > 2.0 * scale,
            "{what}: max |x| {max}"
        );
    } else {
        assert!(max < scale && max > 0.99 * scale, "{what}: max |x| {max}");
    }
}

#[test]
fn reset_noise_statistics() {
    const RESETS: usize = 1500;
    for Spec {
        name,
        nq,
        nv,
        noise: scale,
        normal_qvel: normal,
        ..
    } in SPECS
    {
        let exact = EnvOptions {
            reset_noise_scale: Some(0.0),
            ..Default::default()
        };
        let mut e0 = env::make_with(name, &exact).unwrap();
        e0.reset(Some(0));
        let (qpos0, qvel0) = (e0.qpos().to_vec(), e0.qvel().to_vec());
        assert!(qvel0.iter().all(|&v| v == 0.0));
        let mut e = make(name);
        let (mut dq, mut dv) = (Vec::new(), Vec::new());
        e.reset(Some(2024));
        for _ in 0..RESETS {
            dq.extend(e.qpos().iter().zip(&qpos0).map(|(q, q0)| q - q0));
            dv.extend(e.qvel().iter().zip(&qvel0).map(|(v, v0)| v - v0));
            e.reset(None);
        }
        assert_eq!((dq.len(), dv.len()), (RESETS * nq, RESETS * nv));
        check_noise(&format!("{name} qpos"), &dq, scale, false);
        check_noise(&format!("{name} qvel"), &dv, scale, normal);
        // Per coordinate too, so one coordinate left without noise would show.
        for j in 0..nq {
            let col: Vec<f64> = dq.iter().skip(j).step_by(nq).copied().collect();
            assert!(
                mean_std(&col).1 > 0.9 * scale / 3f64.sqrt(),
                "{name} qpos[{j}]"
            );
        }
    }
    // The option scales the noise.
    let options = EnvOptions {
        reset_noise_scale: Some(0.05),
        ..Default::default()
    };
    let mut e = env::make_with("Hopper-v4", &options).unwrap();
    e.reset(Some(1));
    let mut dq = Vec::new();
    for _ in 0..RESETS {
        dq.push(e.qpos()[1] - 1.25);
        e.reset(None);
    }
    check_noise("Hopper-v4 scale 0.05", &dq, 0.05, false);
}

#[test]
fn truncation_at_step_1000() {
    // HalfCheetah never terminates: truncated exactly at the 1000th step, and again after a reset.
    let mut e = make("HalfCheetah-v4");
    for seed in [0, 1] {
        e.reset(Some(seed));
        for i in 1..=1000 {
            let r = e.step(&[0.3, -0.2, 0.1, 0.0, 0.5, -0.5]).unwrap();
            assert!(!r.terminated);
            assert_eq!(r.truncated, i == 1000, "step {i}");
        }
    }
    // A fallen hopper that is allowed to keep going is terminated at every step, so the 1000th
    // step is both terminated and truncated; the healthy reward is still paid (v4).
    let mut e = make("Hopper-v4");
    let fallen = [0.0, 0.3, 1.4, 0.0, 0.0, 0.0];
    e.set_state(&fallen, &[0.0; 6]).unwrap();
    for i in 1..=1000 {
        let x = e.qpos()[0];
        let r = e.step(&[0.0; 3]).unwrap();
        assert!(r.terminated, "step {i}");
        assert_eq!(r.truncated, i == 1000);
        // Zero action: no control cost, so the reward is forward velocity plus healthy reward 1.
        assert_eq!(r.reward, (e.qpos()[0] - x) / e.dt() + 1.0, "step {i}");
    }
    // With terminate_when_unhealthy=false the same state neither terminates nor earns the
    // healthy reward.
    let noterm = EnvOptions {
        terminate_when_unhealthy: false,
        ..Default::default()
    };
    let mut e = env::make_with("Hopper-v4", &noterm).unwrap();
    e.set_state(&fallen, &[0.0; 6]).unwrap();
    let r = e.step(&[0.0; 3]).unwrap();
    assert!(!r.terminated);
    assert_eq!(r.reward, (e.qpos()[0] - fallen[0]) / e.dt());
}

#[test]
fn envs_are_send_and_independent_across_threads() {
    let handles: Vec<_> = env::ENV_NAMES
        .iter()
        .map(|&name| {
            let mut e = make(name);
            std::thread::spawn(move || {
                e.reset(Some(5));
                let zeros = vec![0.0; e.action_dim()];
                (0..20).map(|_| e.step(&zeros).unwrap().reward).sum::<f64>()
            })
        })
        .collect();
    let sums: Vec<f64> = handles.into_iter().map(|h| h.join().unwrap()).collect();
    for (&name, sum) in env::ENV_NAMES.iter().zip(sums) {
        let mut e = make(name);
        e.reset(Some(5));
        let zeros = vec![0.0; e.action_dim()];
        assert_eq!(
            sum,
            (0..20).map(|_| e.step(&zeros).unwrap().reward).sum::<f64>(),
            "{name}"
        );
    }
}

#[test]
fn no_mujoco_log_file_in_working_directory() {
    // HalfCheetah's XML makes MuJoCo 3.17 warn about settotalmass.
    let log = std::env::current_dir().unwrap().join("MUJOCO_LOG.TXT");
    let existed = log.exists();
    make("HalfCheetah-v4").reset(Some(0));
    assert!(existed || !log.exists(), "MuJoCo wrote {}", log.display());
}
