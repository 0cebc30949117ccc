//! One loop's settings and one episode's plant side.

use crate::ConditionsError;
use crate::converters::{Adc, Pwm, default_obs_range};
use crate::faults::{FaultConfig, Faults, WireFate};
use hil_link::Observation;
use serde::{Deserialize, Serialize};
use snn_core::{LoopRecord, MAX_HISTORY};
use std::collections::VecDeque;

/// The settings of a control loop: converters, actuation latency and faults.
///
/// The default is the ideal loop (no converters, no delay, no faults), which is how the trainer
/// runs unless told otherwise.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LoopConditions {
    /// ADC resolution in bits (1..=16); `None`: the controller gets Q15.16 of each value.
    pub obs_bits: Option<u8>,
    /// ADC full scale (±) per channel, or one value for all; `None`: [`default_obs_range`].
    pub obs_range: Option<Vec<f64>>,
    /// PWM resolution in bits (2..=16); `None`: the command is applied as computed.
    pub act_bits: Option<u8>,
    /// Control periods between an observation and the application of its command.
    pub latency: usize,
    /// With a value, each episode draws its latency uniformly from `latency_min..=latency`
    /// (domain randomisation over delays).
    pub latency_min: Option<usize>,
    /// Sensor noise, lost and corrupted frames.
    pub faults: FaultConfig,
}

/// Named sets of conditions (`--loop NAME`); each uses the HIL's 12-bit converters.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Profile {
    /// 12-bit ADC and PWM, nothing else.
    Mcu,
    /// The converters and one period of actuation latency.
    Latency1,
    /// The converters and 10 % lost sensor frames.
    Drops,
    /// The converters, latency 1, 5 % lost and 5 % corrupted frames, sensor noise 0.01.
    Faults,
}

impl Profile {
    /// Every profile with its name.
    pub const ALL: [(&'static str, Profile); 4] = [
        ("mcu", Profile::Mcu),
        ("latency1", Profile::Latency1),
        ("drops", Profile::Drops),
        ("faults", Profile::Faults),
    ];

    /// The profile called `name`, or an error listing the names.
    pub fn named(name: &str) -> Result<Profile, ConditionsError> {
        Self::ALL
            .iter()
            .find(|(n, _)| *n == name)
            .map(|&(_, p)| p)
            .ok_or_else(|| {
                let names: Vec<_> = Self::ALL.iter().map(|(n, _)| *n).collect();
                ConditionsError(format!(
                    "unknown loop profile {name:?} (known: {})",
                    names.join(", ")
                ))
            })
    }

    /// The conditions of this profile.
    pub fn conditions(self) -> LoopConditions {
        let mcu = LoopConditions {
            obs_bits: Some(12),
            act_bits: Some(12),
            ..LoopConditions::default()
        };
        match self {
            Profile::Mcu => mcu,
            Profile::Latency1 => LoopConditions { latency: 1, ..mcu },
            Profile::Drops => LoopConditions {
                faults: FaultConfig {
                    drop_rate: 0.1,
                    ..FaultConfig::default()
                },
                ..mcu
            },
            Profile::Faults => LoopConditions {
                latency: 1,
                faults: FaultConfig {
                    noise: 0.01,
                    drop_rate: 0.05,
                    corrupt_rate: 0.05,
                },
                ..mcu
            },
        }
    }
}

impl LoopConditions {
    /// Whether this is the ideal loop.
    pub fn is_nominal(&self) -> bool {
        *self == LoopConditions::default()
    }

    /// What differs from the ideal loop, e.g. `ADC 12, PWM 12, latency 1, drop 0.05`; `ideal`
    /// for the ideal loop (legends and labels, where runs of one method in different loops must
    /// not be mistaken for seeds of one).
    pub fn label(&self) -> String {
        let mut parts = Vec::new();
        if let Some(b) = self.obs_bits {
            parts.push(format!("ADC {b}"));
        }
        if self.obs_range.is_some() {
            parts.push("ADC range given".to_owned());
        }
        if let Some(b) = self.act_bits {
            parts.push(format!("PWM {b}"));
        }
        match self.latency_min {
            Some(lo) => parts.push(format!("latency {lo}..={}", self.latency)),
            None if self.latency > 0 => parts.push(format!("latency {}", self.latency)),
            None => {}
        }
        let f = &self.faults;
        for (name, v) in [
            ("drop", f.drop_rate),
            ("corrupt", f.corrupt_rate),
            ("noise", f.noise),
        ] {
            if v != 0.0 {
                parts.push(format!("{name} {v}"));
            }
        }
        if parts.is_empty() {
            "ideal".to_owned()
        } else {
            parts.join(", ")
        }
    }

    /// Commands an actor trained for this loop keeps as input: the largest latency, and at least
    /// one where frames can be lost, since then the command the plant holds is part of the state.
    pub fn history(&self) -> usize {
        let loses_frames = self.faults.drop_rate > 0.0 || self.faults.corrupt_rate > 0.0;
        if loses_frames {
            self.latency.max(1)
        } else {
            self.latency
        }
    }

    /// Checks everything a plant can check without a task (ranges, rates, bits).
    pub fn validate(&self) -> Result<(), ConditionsError> {
        self.faults.validate()?;
        if let Some(b) = self.obs_bits
            && !(1..=16).contains(&b)
        {
            return Err(ConditionsError(format!(
                "--obs-bits {b}: ADC resolution must be 1..=16 (0 = unquantised)"
            )));
        }
        if let Some(b) = self.act_bits
            && !(2..=16).contains(&b)
        {
            return Err(ConditionsError(format!(
                "--act-bits {b}: PWM resolution must be 2..=16 (0 = unquantised)"
            )));
        }
        if let Some(m) = self.latency_min
            && m > self.latency
        {
            return Err(ConditionsError(format!(
                "--latency-min {m} is above --latency {}",
                self.latency
            )));
        }
        Ok(())
    }

    /// [`LoopConditions::validate`] plus what a deployed controller must honour for an actor
    /// trained under these conditions: its command history is at most
    /// [`snn_core::MAX_HISTORY`] commands.
    pub fn validate_for_training(&self) -> Result<(), ConditionsError> {
        self.validate()?;
        if self.history() > MAX_HISTORY {
            return Err(ConditionsError(format!(
                "--latency {} needs a command history of {} commands; a controller keeps at most \
                 {MAX_HISTORY} (snn_core::MAX_HISTORY)",
                self.latency,
                self.history()
            )));
        }
        Ok(())
    }

    /// The record an exported model keeps of these conditions.
    pub fn record(&self) -> LoopRecord {
        let narrow = |x: usize| x.min(u8::MAX as usize) as u8;
        LoopRecord {
            history: narrow(self.history()),
            latency: narrow(self.latency),
            latency_min: narrow(self.latency_min.unwrap_or(self.latency)),
            obs_bits: self.obs_bits.unwrap_or(0),
            act_bits: self.act_bits.unwrap_or(0),
            noise: self.faults.noise as f32,
            drop_rate: self.faults.drop_rate as f32,
            corrupt_rate: self.faults.corrupt_rate as f32,
        }
    }

    /// The ADC full scales of `obs_dim` channels of `env`.
    pub fn obs_ranges(&self, env: &str, obs_dim: usize) -> Result<Vec<f64>, ConditionsError> {
        match &self.obs_range {
            None => Ok(default_obs_range(env, obs_dim)),
            Some(r) if r.len() == 1 => Ok(vec![r[0]; obs_dim]),
            Some(r) if r.len() == obs_dim => Ok(r.clone()),
            Some(r) => Err(ConditionsError(format!(
                "--obs-range has {} values for {obs_dim} observations of {env} (give one or \
                 {obs_dim})",
                r.len()
            ))),
        }
    }
}

/// One sensor frame as the plant produced it.
#[derive(Clone, Debug, PartialEq)]
pub struct Sensed {
    /// What the frame carries (ADC counts or Q15.16 values).
    pub frame: Observation,
    /// What happens to it on the wire.
    pub fate: WireFate,
}

/// What [`PlantLoop`] keeps between periods, for a checkpoint taken mid-episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlantState {
    /// Position of the fault generator (a u128, as text: TOML and JSON have no 128-bit ints).
    pub position: String,
    /// This episode's latency.
    pub latency: usize,
    /// Commands computed but not yet applied, with the period each is due.
    pub in_flight: Vec<(usize, Vec<f32>)>,
    /// The command applied last.
    pub held: Vec<f32>,
    /// Periods so far.
    pub step: usize,
}

/// One episode's plant side of the loop: it samples each observation through the noise and the
/// ADC, decides the fate of its frame, applies each command `latency` periods after the
/// observation it answers (through the PWM stage) and holds the last command while none is due.
/// Until the first command arrives it applies the neutral command (the centre of the bounds).
pub struct PlantLoop {
    adc: Adc,
    pwm: Pwm,
    faults: Faults,
    latency: usize,
    in_flight: VecDeque<(usize, Vec<f32>)>,
    held: Vec<f32>,
    step: usize,
}

impl PlantLoop {
    /// The loop of the episode seeded `seed` on `env` (its observation size and action bounds).
    pub fn new(
        conditions: &LoopConditions,
        env: &str,
        obs_dim: usize,
        low: &[f32],
        high: &[f32],
        seed: u64,
    ) -> Result<Self, ConditionsError> {
        conditions.validate()?;
        let adc = Adc::new(conditions.obs_bits, &conditions.obs_ranges(env, obs_dim)?)?;
        let pwm = Pwm::new(conditions.act_bits, low, high)?;
        Self::with(adc, pwm, conditions, seed)
    }

    /// The loop with converters built by the caller (e.g. from a HIL run's settings).
    pub fn with(
        adc: Adc,
        pwm: Pwm,
        conditions: &LoopConditions,
        seed: u64,
    ) -> Result<Self, ConditionsError> {
        let mut faults = Faults::new(conditions.faults, seed)?;
        let latency = match conditions.latency_min {
            // Drawn first, so a fixed latency leaves the fault draws as they were.
            Some(m) if m < conditions.latency => {
                m + faults.draw_range((conditions.latency - m + 1) as u32) as usize
            }
            _ => conditions.latency,
        };
        let held = pwm.neutral();
        Ok(PlantLoop {
            adc,
            pwm,
            faults,
            latency,
            in_flight: VecDeque::new(),
            held,
            step: 0,
        })
    }

    /// This episode's latency.
    pub fn latency(&self) -> usize {
        self.latency
    }

    /// The PWM stage (to turn a controller's command bits into an applied command).
    pub fn pwm(&self) -> &Pwm {
        &self.pwm
    }

    /// Whether the ADC quantises.
    pub fn adc(&self) -> &Adc {
        &self.adc
    }

    /// This period's sensor frame for the observation `obs`, and its fate.
    pub fn sense(&mut self, obs: &[f64]) -> Result<Sensed, ConditionsError> {
        let mut x = obs.to_vec();
        self.faults.perturb(&mut x);
        let frame = self.adc.sample(&x)?;
        let fate = self.faults.fate();
        Ok(Sensed { frame, fate })
    }

    /// Ends the period: `command` is what the controller answered this period's frame with
    /// (already through [`Pwm`]; `None` without an answer); returns the command applied now.
    pub fn actuate(&mut self, command: Option<Vec<f32>>) -> &[f32] {
        let k = self.step;
        if let Some(c) = command {
            self.in_flight.push_back((k + self.latency, c));
        }
        while let Some((due, _)) = self.in_flight.front()
            && *due <= k
        {
            if let Some((_, c)) = self.in_flight.pop_front() {
                self.held = c;
            }
        }
        self.step += 1;
        &self.held
    }

    /// The state to continue this episode from ([`PlantLoop::restore`]).
    pub fn state(&self) -> PlantState {
        PlantState {
            position: self.faults.position().to_string(),
            latency: self.latency,
            in_flight: self.in_flight.iter().cloned().collect(),
            held: self.held.clone(),
            step: self.step,
        }
    }

    /// Continues an episode of the same conditions and seed from `state`.
    pub fn restore(&mut self, state: &PlantState) -> Result<(), ConditionsError> {
        let position = state
            .position
            .parse::<u128>()
            .map_err(|e| ConditionsError(format!("loop state position: {e}")))?;
        self.faults.set_position(position);
        self.latency = state.latency;
        self.in_flight = state.in_flight.iter().cloned().collect();
        self.held = state.held.clone();
        self.step = state.step;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn conditions() -> LoopConditions {
        LoopConditions {
            latency: 2,
            ..Profile::Faults.conditions()
        }
    }

    #[test]
    fn labels_name_what_differs_from_the_ideal_loop() {
        assert_eq!(LoopConditions::default().label(), "ideal");
        assert_eq!(
            Profile::Faults.conditions().label(),
            "ADC 12, PWM 12, latency 1, drop 0.05, corrupt 0.05, noise 0.01"
        );
        let dr = LoopConditions {
            latency_min: Some(0),
            ..Profile::Latency1.conditions()
        };
        assert_eq!(dr.label(), "ADC 12, PWM 12, latency 0..=1");
    }

    #[test]
    fn commands_arrive_latency_periods_later_and_are_held() {
        let c = LoopConditions {
            latency: 2,
            ..LoopConditions::default()
        };
        let mut p = PlantLoop::new(&c, "X", 1, &[-1.0], &[1.0], 0).unwrap();
        assert_eq!(p.actuate(Some(vec![0.5])), [0.0]);
        assert_eq!(p.actuate(None), [0.0]);
        assert_eq!(p.actuate(Some(vec![0.7])), [0.5]);
        assert_eq!(p.actuate(None), [0.5]);
        assert_eq!(p.actuate(None), [0.7]);
    }

    #[test]
    fn a_restored_loop_continues_exactly() {
        let c = conditions();
        let run = |p: &mut PlantLoop, steps: std::ops::Range<usize>| {
            steps
                .map(|i| {
                    let s = p.sense(&[0.1 * i as f64; 11]).unwrap();
                    let applied = p
                        .actuate(s.fate.delivered().then(|| vec![i as f32]))
                        .to_vec();
                    (s, applied)
                })
                .collect::<Vec<_>>()
        };
        let mut a =
            PlantLoop::new(&c, "InvertedDoublePendulum-v4", 11, &[-1.0], &[1.0], 9).unwrap();
        let whole = run(&mut a, 0..40);
        let mut b =
            PlantLoop::new(&c, "InvertedDoublePendulum-v4", 11, &[-1.0], &[1.0], 9).unwrap();
        let first = run(&mut b, 0..15);
        let state = b.state();
        let mut c2 =
            PlantLoop::new(&c, "InvertedDoublePendulum-v4", 11, &[-1.0], &[1.0], 9).unwrap();
        c2.restore(&state).unwrap();
        let rest = run(&mut c2, 15..40);
        assert_eq!(whole[..15], first[..]);
        assert_eq!(whole[15..], rest[..]);
        assert!(whole.iter().any(|(s, _)| !s.fate.delivered()));
    }

    #[test]
    fn randomised_latency_stays_in_its_range_and_bad_settings_name_their_limit() {
        let c = LoopConditions {
            latency: 3,
            latency_min: Some(1),
            ..LoopConditions::default()
        };
        let seen: std::collections::BTreeSet<_> = (0..50)
            .map(|s| {
                PlantLoop::new(&c, "X", 1, &[-1.0], &[1.0], s)
                    .unwrap()
                    .latency()
            })
            .collect();
        assert_eq!(seen.into_iter().collect::<Vec<_>>(), [1, 2, 3]);
        let long = LoopConditions {
            latency: MAX_HISTORY + 1,
            ..LoopConditions::default()
        };
        assert!(
            long.validate().is_ok(),
            "a plant may delay as long as it likes"
        );
        let e = long.validate_for_training().unwrap_err().0;
        assert!(e.contains("snn_core::MAX_HISTORY"), "{e}");
        let bits = LoopConditions {
            act_bits: Some(1),
            ..LoopConditions::default()
        };
        assert!(bits.validate().unwrap_err().0.contains("--act-bits 1"));
        assert!(
            Profile::named("latency2")
                .unwrap_err()
                .0
                .contains("latency1")
        );
        assert_eq!(Profile::named("faults").unwrap(), Profile::Faults);
        assert_eq!(Profile::Faults.conditions().record().history, 1);
    }
}
