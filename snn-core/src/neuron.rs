//! The spiking neuron models (LIF, CLIF, DN): the one definition of their dynamics.
//!
//! Both numeric paths of snn-core and the trainer's spiking layers step neurons through
//! [`Dynamics::step`], so the constants, the update order and the reset rule exist once.

use crate::scalar::Scalar;
use serde::{Deserialize, Serialize};

/// Which neuron model the spiking layers use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum NeuronKind {
    /// Leaky integrate-and-fire: `H = λ·H·(1−S) + I`, no current leak (paper Eq. 4-5).
    Lif,
    /// Current-based LIF (PopSAN): `I = α·I + W·S + b`, then the LIF membrane (paper Eq. 17).
    Clif,
    /// Second-order dynamic neuron of MDC-SAN (paper Eq. 20).
    Dn,
}

impl NeuronKind {
    /// State words each neuron of this kind keeps between timesteps (membrane, current, resistance).
    pub const fn state_words(self) -> usize {
        match self {
            NeuronKind::Lif => 1,
            NeuronKind::Clif => 2,
            NeuronKind::Dn => 3,
        }
    }

    /// Lower-case name as used on command lines and in logs.
    pub const fn name(self) -> &'static str {
        match self {
            NeuronKind::Lif => "lif",
            NeuronKind::Clif => "clif",
            NeuronKind::Dn => "dn",
        }
    }
}

/// Sign convention for θu in the DN resistance update `dU = θv·V ± θu·U`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum DnThetaUSign {
    /// `dU = θv·V + θu·U`, as the authors' public code computes it (the default).
    Plus,
    /// `dU = θv·V − θu·U`, as written in the paper (Eq. 19-20) and in MDC-SAN.
    Minus,
}

/// The constants of one neuron model, in f32 as stored in a model file.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct NeuronParams {
    /// The neuron model.
    pub kind: NeuronKind,
    /// Membrane leak λ (LIF, CLIF).
    pub v_decay: f32,
    /// Current leak α (CLIF, DN).
    pub i_decay: f32,
    /// Firing threshold V_th: a spike is emitted when the membrane is strictly above it.
    pub v_th: f32,
    /// DN conductivity of the membrane in the resistance update, θv.
    pub dn_theta_v: f32,
    /// DN conductivity of the resistance, θu (magnitude; the sign is `dn_theta_u_sign`).
    pub dn_theta_u: f32,
    /// Sign convention applied to θu.
    pub dn_theta_u_sign: DnThetaUSign,
    /// DN reset potential V_reset (θr).
    pub dn_v_reset: f32,
    /// DN resistance increment per spike, θs.
    pub dn_theta_s: f32,
}

impl NeuronParams {
    /// The reference constants (paper Tables 3-4, authors' code) for a neuron kind.
    pub const fn reference(kind: NeuronKind) -> Self {
        NeuronParams {
            kind,
            v_decay: 0.75,
            i_decay: 0.5,
            v_th: 0.5,
            dn_theta_v: -0.172,
            dn_theta_u: 0.529,
            dn_theta_u_sign: DnThetaUSign::Plus,
            dn_v_reset: 0.021,
            dn_theta_s: 0.132,
        }
    }

    /// Every constant with its name, for validation and reporting.
    pub fn named_values(&self) -> [(&'static str, f32); 7] {
        [
            ("v_decay", self.v_decay),
            ("i_decay", self.i_decay),
            ("v_th", self.v_th),
            ("dn_theta_v", self.dn_theta_v),
            ("dn_theta_u", self.dn_theta_u),
            ("dn_v_reset", self.dn_v_reset),
            ("dn_theta_s", self.dn_theta_s),
        ]
    }
}

/// The state one neuron carries from timestep to timestep, already reset where it fired.
///
/// Storing the post-reset values (`H·(1 − S)`, and for DN `V·(1 − S) + V_reset·S`,
/// `U + θs·S`) gives the same arithmetic as the reference, which multiplies by (1 − S_{t−1}) at
/// the start of the next step, without keeping the spike bit.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct NeuronState<S> {
    /// Synaptic current C (CLIF, DN); unused by LIF.
    pub c: S,
    /// Membrane potential H (LIF/CLIF) or V (DN), after reset.
    pub v: S,
    /// DN resistance U, after the spike increment; unused otherwise.
    pub u: S,
}

/// What one neuron did in one timestep.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Fired<S> {
    /// S_t: whether the membrane was strictly above threshold.
    pub spike: bool,
    /// The membrane value compared with the threshold (before reset): H_t, the surrogate's argument.
    pub h: S,
}

/// Neuron constants converted to the scalar type of one numeric path.
#[derive(Clone, Copy, Debug)]
pub struct Dynamics<S> {
    /// The neuron model.
    pub kind: NeuronKind,
    /// Membrane leak λ.
    pub v_decay: S,
    /// Current leak α.
    pub i_decay: S,
    /// Firing threshold.
    pub v_th: S,
    /// DN θv.
    pub theta_v: S,
    /// DN θu with its sign applied.
    pub theta_u: S,
    /// DN reset potential.
    pub v_reset: S,
    /// DN resistance increment per spike.
    pub theta_s: S,
}

impl<S: Scalar> Dynamics<S> {
    /// Converts the stored constants to this path's scalar (rounded to nearest for fixed point).
    pub fn new(p: &NeuronParams) -> Self {
        let theta_u = match p.dn_theta_u_sign {
            DnThetaUSign::Plus => p.dn_theta_u,
            DnThetaUSign::Minus => -p.dn_theta_u,
        };
        Dynamics {
            kind: p.kind,
            v_decay: S::from_f32(p.v_decay),
            i_decay: S::from_f32(p.i_decay),
            v_th: S::from_f32(p.v_th),
            theta_v: S::from_f32(p.dn_theta_v),
            theta_u: S::from_f32(theta_u),
            v_reset: S::from_f32(p.dn_v_reset),
            theta_s: S::from_f32(p.dn_theta_s),
        }
    }

    /// LIF: `H_t = λ·H_{t−1}·(1 − S_{t−1}) + I_t`, `S_t = [H_t > V_th]`, hard reset to 0.
    #[inline(always)]
    pub fn lif(&self, v: &mut S, input: S) -> Fired<S> {
        let h = self.v_decay.decay(*v).add(input);
        let spike = h > self.v_th;
        *v = if spike { S::ZERO } else { h };
        Fired { spike, h }
    }

    /// CLIF: `C_t = α·C_{t−1} + I_t`, then the LIF membrane driven by C_t.
    #[inline(always)]
    pub fn clif(&self, c: &mut S, v: &mut S, input: S) -> Fired<S> {
        *c = self.i_decay.decay(*c).add(input);
        self.lif(v, *c)
    }

    /// DN: `C = α·C + I; dV = V² − V − U + C; dU = θv·V ± θu·U; V += dV; U += dU; S = [V > V_th]`,
    /// then on a spike `V = V_reset`, `U += θs` (applied here, ahead of the next step).
    #[inline(always)]
    pub fn dn(&self, c: &mut S, v: &mut S, u: &mut S, input: S) -> Fired<S> {
        *c = self.i_decay.decay(*c).add(input);
        let dv = v.mul(*v).sub(*v).sub(*u).add(*c);
        let du = self.theta_v.mul(*v).add(self.theta_u.mul(*u));
        let h = v.add(dv);
        *u = u.add(du);
        let spike = h > self.v_th;
        if spike {
            *v = self.v_reset;
            *u = u.add(self.theta_s);
        } else {
            *v = h;
        }
        Fired { spike, h }
    }

    /// Advances one neuron of this kind by one timestep given its input `W·S^{l−1}_t + b`.
    #[inline(always)]
    pub fn step(&self, st: &mut NeuronState<S>, input: S) -> Fired<S> {
        match self.kind {
            NeuronKind::Lif => self.lif(&mut st.v, input),
            NeuronKind::Clif => self.clif(&mut st.c, &mut st.v, input),
            NeuronKind::Dn => self.dn(&mut st.c, &mut st.v, &mut st.u, input),
        }
    }
}

/// The soft-reset integrate-and-fire neuron of the population encoder.
///
/// `V ← V + A; S = [V > θ]; V ← V − θ·S`, with θ = 0.999 in the reference code.
#[inline(always)]
pub fn encoder_step<S: Scalar>(v: &mut S, stimulation: S, threshold: S) -> bool {
    *v = v.add(stimulation);
    let s = *v > threshold;
    if s {
        *v = v.sub(threshold);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The reference code's formulation, spike bit kept and reset applied at the next step.
    fn reference_trace(kind: NeuronKind, inputs: &[f32]) -> [bool; 16] {
        let (mut c, mut h, mut u, mut s) = (0.0f32, 0.0f32, 0.0f32, 0.0f32);
        let mut out = [false; 16];
        for (t, &i) in inputs.iter().enumerate() {
            match kind {
                NeuronKind::Lif => {
                    h = 0.75 * h * (1.0 - s) + i;
                    s = (h > 0.5) as u8 as f32;
                }
                NeuronKind::Clif => {
                    c = 0.5 * c + i;
                    h = 0.75 * h * (1.0 - s) + c;
                    s = (h > 0.5) as u8 as f32;
                }
                NeuronKind::Dn => {
                    c = 0.5 * c + i;
                    h = h * (1.0 - s) + 0.021 * s;
                    u += 0.132 * s;
                    let dv = h * h - h - u + c;
                    let du = -0.172 * h + 0.529 * u;
                    h += dv;
                    u += du;
                    s = (h > 0.5) as u8 as f32;
                }
            }
            out[t] = s > 0.0;
        }
        out
    }

    #[test]
    fn matches_reference_formulation_bit_for_bit() {
        let inputs = [
            0.3, 0.4, 0.9, -0.2, 0.6, 0.6, 0.1, 0.0, 1.2, 0.55, 0.3, 0.3, 0.3, 0.7, -1.0, 0.8,
        ];
        for kind in [NeuronKind::Lif, NeuronKind::Clif, NeuronKind::Dn] {
            let d = Dynamics::<f32>::new(&NeuronParams::reference(kind));
            let mut st = NeuronState::default();
            let mut got = [false; 16];
            for (t, &i) in inputs.iter().enumerate() {
                got[t] = d.step(&mut st, i).spike;
            }
            let want = reference_trace(kind, &inputs);
            assert_eq!(got, want, "{kind:?}");
            assert!(
                want.iter().any(|&s| s) && want.iter().any(|&s| !s),
                "{kind:?} trace is trivial"
            );
        }
    }

    #[test]
    fn encoder_soft_reset_keeps_the_excess() {
        let mut v = 0.0f32;
        let spikes: [bool; 5] = core::array::from_fn(|_| encoder_step(&mut v, 0.6, 0.999));
        assert_eq!(spikes, [false, true, false, true, true]);
        assert!((v - (3.0 - 3.0 * 0.999)).abs() < 1e-6);
    }
}
