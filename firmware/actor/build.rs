//! Copies the model chosen by `SNN_MODEL` into OUT_DIR.
//!
//! With the `embedded-only` feature it also writes `model_dims.rs`, the workspace capacities that
//! model needs, and refuses to build with a model the firmware could not run.
use std::path::PathBuf;
use std::{env, fs};

fn main() {
    let out = PathBuf::from(env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    // Relative paths are taken from the firmware directory, where `cargo build` runs.
    let firmware =
        PathBuf::from(env::var_os("CARGO_MANIFEST_DIR").expect("cargo sets it")).join("..");
    let model = env::var_os("SNN_MODEL")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("../snn-core/tests/golden/lif_i16.snn"));
    let model = if model.is_absolute() {
        model
    } else {
        firmware.join(model)
    };
    fs::copy(&model, out.join("model.snn"))
        .unwrap_or_else(|e| panic!("SNN_MODEL={}: {e}", model.display()));
    if env::var_os("CARGO_FEATURE_EMBEDDED_ONLY").is_some() {
        let bytes = fs::read(&model).expect("just copied");
        let buf = snn_core::AlignedBuf::new(&bytes);
        let m = buf
            .model()
            .unwrap_or_else(|e| panic!("SNN_MODEL={}: {e}", model.display()));
        snn_core::FixedActor::new(&m)
            .unwrap_or_else(|e| panic!("SNN_MODEL={}: {e}", model.display()));
        let h = &m.header;
        let dims = [
            (
                "STATE",
                "State words the embedded model needs",
                m.state_words(),
            ),
            (
                "WIDTH",
                "Widest population of the embedded model",
                m.max_width(),
            ),
            (
                "OBS",
                "Actor input values of the embedded model (sensor values and command history)",
                h.obs_dim as usize,
            ),
            (
                "HISTORY",
                "Command-history values of the embedded model (history × act_dim)",
                m.control.history as usize * h.act_dim as usize,
            ),
            (
                "ACT",
                "Action dimension of the embedded model",
                h.act_dim as usize,
            ),
            (
                "POPULATIONS",
                "Encoder plus spiking layers",
                m.layers.len() + 1,
            ),
            (
                "OUTPUTS",
                "Output neurons of the embedded model",
                h.output_neurons(),
            ),
        ]
        .map(|(name, doc, v)| format!("/// {doc}.\npub const {name}: usize = {v};\n"))
        .concat()
            + &format!(
                "/// Whether the embedded model needs the baselines' architecture code (else only \
                 the PopSAN path is compiled).\npub const GENERAL: bool = {};\n",
                !m.arch.is_popsan()
            );
        fs::write(out.join("model_dims.rs"), dims).expect("OUT_DIR is writable");
        fs::write(out.join("model_static.rs"), model_static(&m, buf.bytes()))
            .expect("OUT_DIR is writable");
    }
    println!("cargo:rerun-if-env-changed=SNN_MODEL");
    println!("cargo:rerun-if-changed={}", model.display());
}

/// `f32` as an exact constant expression.
fn f(x: f32) -> String {
    format!("f32::from_bits({:#010x})", x.to_bits())
}

fn floats(xs: &[f32]) -> String {
    xs.iter().map(|&x| f(x)).collect::<Vec<_>>().join(", ")
}

fn ints<T: ToString>(xs: &[T]) -> String {
    xs.iter().map(T::to_string).collect::<Vec<_>>().join(", ")
}

/// The helper that turns bytes of the embedded file back into a `&str`, at compile time.
const TEXT_FN: &str = "
/// `len` bytes at `offset` of the embedded file as text (build.rs took them from a string the
/// loader had checked, so this never fails; it is evaluated at compile time).
const fn text(offset: usize, len: usize) -> &'static str {
    match core::str::from_utf8(blob::<u8>(offset, len)) {
        Ok(s) => s,
        Err(_) => panic!(\"an embedded provenance string is not UTF-8\"),
    }
}
";

/// Rust source of a `static MODEL` equal to `m`, which `Model::from_bytes` parsed from `file`:
/// every array and provenance string becomes a slice of the embedded file at the offset where
/// the loader found it.
fn model_static(m: &snn_core::Model<'_>, file: &[u8]) -> String {
    use snn_core::model::Weights;
    let blob = |ptr: *const u8, len: usize| {
        let offset = ptr as usize - file.as_ptr() as usize;
        assert!(offset + len <= file.len(), "an array outside the file");
        format!("blob({offset}, {len})")
    };
    let slice = |s: &[f32]| blob(s.as_ptr().cast(), s.len());
    let islice = |s: &[i32]| blob(s.as_ptr().cast(), s.len());
    let h = &m.header;
    let n = &h.neuron;
    let neuron = format!(
        "snn_core::NeuronParams {{ kind: snn_core::NeuronKind::{:?}, v_decay: {}, i_decay: {}, \
         v_th: {}, dn_theta_v: {}, dn_theta_u: {}, \
         dn_theta_u_sign: snn_core::neuron::DnThetaUSign::{:?}, dn_v_reset: {}, dn_theta_s: {} }}",
        n.kind,
        f(n.v_decay),
        f(n.i_decay),
        f(n.v_th),
        f(n.dn_theta_v),
        f(n.dn_theta_u),
        n.dn_theta_u_sign,
        f(n.dn_v_reset),
        f(n.dn_theta_s)
    );
    let header = format!(
        "snn_core::model::Header {{ neuron: {neuron}, timesteps: {}, obs_dim: {}, act_dim: {}, \
         enc_pop: {}, dec_pop: {}, enc_threshold: {}, hidden: heapless::Vec::from_array([{}]), \
         weights: snn_core::WeightFormat::{:?}, shifts: heapless::Vec::from_array([{}]), \
         action_low: heapless::Vec::from_array([{}]), \
         action_high: heapless::Vec::from_array([{}]) }}",
        h.timesteps,
        h.obs_dim,
        h.act_dim,
        h.enc_pop,
        h.dec_pop,
        f(h.enc_threshold),
        ints(&h.hidden),
        h.weights,
        ints(&h.shifts),
        floats(&h.action_low),
        floats(&h.action_high),
    );
    let weights = |w: &Weights<'_>| match *w {
        Weights::F32(w) => format!("Weights::F32({})", slice(w)),
        Weights::I16 { w, shift } => format!(
            "Weights::I16 {{ w: {}, shift: {shift} }}",
            blob(w.as_ptr().cast(), w.len())
        ),
        Weights::I8 { w, shift } => format!(
            "Weights::I8 {{ w: {}, shift: {shift} }}",
            blob(w.as_ptr().cast(), w.len())
        ),
    };
    let layers = m
        .layers
        .iter()
        .map(|l| {
            let weights = weights(&l.weights);
            format!(
                "snn_core::model::Layer {{ inputs: {}, outputs: {}, weights: {weights}, \
                 bias: {}, bias_q: {} }}",
                l.inputs,
                l.outputs,
                slice(l.bias),
                islice(l.bias_q)
            )
        })
        .collect::<Vec<_>>()
        .join(",\n        ");
    // The strings stay in the embedded file, like the arrays.
    let text = |s: &str| {
        let offset = s.as_ptr() as usize - file.as_ptr() as usize;
        assert!(offset + s.len() <= file.len(), "a string outside the file");
        format!("text({offset}, {})", s.len())
    };
    // Only a model with a provenance record uses `text`, so only then is it written out.
    let (provenance, text_fn) = match m.provenance() {
        Some(p) => (
            format!(
                "Some(snn_core::Provenance {{ env: {}, method: {}, run: {}, trainer_version: {}, \
             steps: {}, seed: {}, eval_return: {} }})",
                text(p.env),
                text(p.method),
                text(p.run),
                text(p.trainer_version),
                p.steps,
                p.seed,
                f(p.eval_return)
            ),
            TEXT_FN,
        ),
        None => ("None".into(), ""),
    };
    let fixed = match &m.fixed {
        Some(p) => format!(
            "Some(snn_core::model::FixedParams {{ enc_mu: {}, enc_inv_sigma: {}, dec_w: {}, \
             dec_b: {} }})",
            islice(p.enc_mu),
            islice(p.enc_inv_sigma),
            islice(p.dec_w),
            islice(p.dec_b)
        ),
        None => "None".into(),
    };
    let a = &m.arch;
    let arch = format!(
        "snn_core::Architecture {{ encoder: snn_core::Encoder::{:?}, \
         decoder: snn_core::Decoder::{:?}, mem_decay: {}, intra: {}, intra_shift: {} }}",
        a.encoder,
        a.decoder,
        f(a.mem_decay),
        a.intra,
        a.intra_shift
    );
    let c = &m.control;
    let control = format!(
        "snn_core::LoopRecord {{ history: {}, latency: {}, latency_min: {}, obs_bits: {}, \
         act_bits: {}, noise: {}, drop_rate: {}, corrupt_rate: {} }}",
        c.history,
        c.latency,
        c.latency_min,
        c.obs_bits,
        c.act_bits,
        f(c.noise),
        f(c.drop_rate),
        f(c.corrupt_rate)
    );
    let intra = match &m.intra {
        Some(i) => format!(
            "Some(snn_core::model::Intra {{ weights: {}, bias: {}, bias_q: {} }})",
            weights(&i.weights),
            slice(i.bias),
            islice(i.bias_q)
        ),
        None => "None".into(),
    };
    format!(
        "use snn_core::model::Weights;\n{text_fn}\n\
         /// The embedded model as `Model::from_bytes` returned it to build.rs.\n\
         pub static MODEL: snn_core::Model<'static> = snn_core::Model {{\n    header: {header},\n    \
         enc_mu: {},\n    enc_sigma: {},\n    layers: heapless::Vec::from_array([\n        {layers}\n    ]),\n    \
         dec_w: {},\n    dec_b: {},\n    fixed: {fixed},\n    arch: {arch},\n    intra: {intra},\n    \
         control: {control},\n    provenance: {provenance},\n}};\n",
        slice(m.enc_mu),
        slice(m.enc_sigma),
        slice(m.dec_w),
        slice(m.dec_b)
    )
}
