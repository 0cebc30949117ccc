//! A spiking actor as a NIR graph (Neuromorphic Intermediate Representation), in the HDF5 layout
//! of the Python `nir` package 1.0.8 (`nir.write`/`nir.read`), so snnTorch, Norse, Lava, Rockpool
//! and the other NIR frameworks can load it. The mapping and its formulas are in docs/nir.md.
//!
//! The graph is `Input → (Affine → LIF | CubaLIF) per layer → Output`: its input is the encoder's
//! spikes at one timestep and its output the output population's spikes. NIR has no node for the
//! tanh squashing, the Gaussian receptive fields, a soft-reset (subtracting) IF neuron or a
//! spike-count readout, so the encoder is described by the `Input` node's metadata and the
//! decoder by the `Output` node's; the graph's metadata holds dt, T, the reset rule and provenance.

use hdf5_metno as hdf5;
use snn_core::model::Weights;
use snn_core::{Decoder, Encoder, Model, NeuronKind};
use std::path::{Path, PathBuf};

/// The time step (s) at which the discrete-time network is the forward-Euler discretisation of
/// the NIR nodes; snnTorch's NIR import assumes exactly this step.
pub const DT: f64 = 1e-4;

/// The `nir` package version whose layout is written (the file's `version` dataset).
pub const NIR_VERSION: &str = "1.0.8";

/// Why a model cannot be written as a NIR graph.
#[derive(Debug, thiserror::Error)]
pub enum NirError {
    /// The model uses something NIR has no node for.
    #[error("{0}; export this actor with --format snn instead")]
    Unsupported(&'static str),
    /// A leak factor of 1 has no finite continuous-time constant.
    #[error(
        "{name} = 1 (no leak) has no finite NIR time constant (tau = dt / (1 - {name})); \
         export this actor with --format snn instead"
    )]
    NoLeak {
        /// Which constant: `v_decay` or `i_decay`.
        name: &'static str,
    },
    /// A string holds a NUL byte, which HDF5 strings cannot.
    #[error("metadata value {0:?} contains a NUL byte")]
    NulInString(String),
    /// The HDF5 library failed.
    #[error("writing HDF5 {}: {source}", .path.display())]
    Hdf5 {
        /// The file being written.
        path: PathBuf,
        /// The library's error.
        source: hdf5::Error,
    },
    /// Reading back or placing the file failed.
    #[error(transparent)]
    Io(#[from] std::io::Error),
}

/// One HDF5 object of the tree `nir.write` produces: a group or a dataset.
#[derive(Clone, Debug, PartialEq)]
enum H5 {
    /// A group with its named children.
    Group(Vec<(String, H5)>),
    /// A scalar variable-length UTF-8 string, as h5py's `string_dtype()`.
    Text(String),
    /// An array of variable-length UTF-8 strings (the edge list).
    Texts(Vec<usize>, Vec<String>),
    /// f32 values with their shape (empty: a scalar).
    F32(Vec<usize>, Vec<f32>),
    /// f64 values with their shape (empty: a scalar).
    F64(Vec<usize>, Vec<f64>),
    /// i64 values with their shape (empty: a scalar).
    I64(Vec<usize>, Vec<i64>),
}

fn group(children: Vec<(&str, H5)>) -> H5 {
    H5::Group(
        children
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect(),
    )
}

fn text(s: &str) -> H5 {
    H5::Text(s.to_string())
}

fn vec_f32(v: Vec<f32>) -> H5 {
    H5::F32(vec![v.len()], v)
}

fn vec_f64(v: Vec<f64>) -> H5 {
    H5::F64(vec![v.len()], v)
}

fn scalar_f32(x: f32) -> H5 {
    H5::F32(vec![], vec![x])
}

fn scalar_f64(x: f64) -> H5 {
    H5::F64(vec![], vec![x])
}

fn scalar_i64(x: i64) -> H5 {
    H5::I64(vec![], vec![x])
}

/// A `(rows, cols)` f32 matrix in row-major order.
fn matrix_f32(rows: usize, cols: usize, v: Vec<f32>) -> H5 {
    H5::F32(vec![rows, cols], v)
}

/// A node's group as `NIRNode.to_dict()` lays it out: `type`, the fields, and `metadata` only if
/// there is any (nir skips an empty one).
fn node(kind: &str, mut fields: Vec<(&str, H5)>, metadata: Vec<(&str, H5)>) -> H5 {
    fields.push(("type", text(kind)));
    if !metadata.is_empty() {
        fields.push(("metadata", group(metadata)));
    }
    group(fields)
}

/// Continuous time constant τ of a leak factor d: forward Euler at dt gives `d = 1 − dt/τ`.
fn tau_of(decay: f32, name: &'static str) -> Result<f64, NirError> {
    if decay >= 1.0 {
        return Err(NirError::NoLeak { name });
    }
    Ok(DT / (1.0 - decay as f64))
}

/// The real value of every weight of a layer, as the f32 path uses them (`q · 2^−shift` exactly
/// for quantised weights), transposed to NIR's `(out, in)` layout.
fn weight_matrix(w: &Weights<'_>, inputs: usize, outputs: usize) -> Vec<f32> {
    // 2^−shift is exact in f32 for every shift the format allows (≤ 24).
    let scale = |shift: u8| 1.0 / (1u32 << shift) as f32;
    let value = |i: usize| match *w {
        Weights::F32(w) => w[i],
        Weights::I16 { w, shift } => w[i] as f32 * scale(shift),
        Weights::I8 { w, shift } => w[i] as f32 * scale(shift),
    };
    let mut m = Vec::with_capacity(inputs * outputs);
    for k in 0..outputs {
        m.extend((0..inputs).map(|j| value(j * outputs + k)));
    }
    m
}

/// The neuron node of one layer of `n` neurons.
fn neuron_node(model: &Model<'_>, n: usize) -> Result<H5, NirError> {
    let p = &model.header.neuron;
    let tau_mem = tau_of(p.v_decay, "v_decay")?;
    // r = τ/dt makes the Euler input gain dt·r/τ exactly 1, as the discrete update adds I as is.
    let r = tau_mem / DT;
    let common = |fields: &mut Vec<(&str, H5)>| {
        fields.push(("r", vec_f64(vec![r; n])));
        fields.push(("v_leak", vec_f32(vec![0.0; n])));
        fields.push(("v_threshold", vec_f32(vec![p.v_th; n])));
        fields.push(("v_reset", vec_f32(vec![0.0; n])));
    };
    let reset = vec![(
        "reset",
        text("hard: v = v_reset in the timestep that fires"),
    )];
    Ok(match p.kind {
        NeuronKind::Lif => {
            let mut f = vec![("tau", vec_f64(vec![tau_mem; n]))];
            common(&mut f);
            node("LIF", f, reset)
        }
        NeuronKind::Clif => {
            let tau_syn = tau_of(p.i_decay, "i_decay")?;
            let mut f = vec![
                ("tau_mem", vec_f64(vec![tau_mem; n])),
                ("tau_syn", vec_f64(vec![tau_syn; n])),
                // w_in = τ_syn/dt: the synaptic current also adds its input with gain 1.
                ("w_in", vec_f64(vec![tau_syn / DT; n])),
            ];
            common(&mut f);
            node("CubaLIF", f, reset)
        }
        NeuronKind::Dn => {
            return Err(NirError::Unsupported(
                "DN neurons (MDC-SAN's dynamic neuron, dV = V² − V − U + C) are quadratic and \
                 NIR's neuron nodes (LI, LIF, CubaLIF, IF) are linear",
            ));
        }
    })
}

/// Refuses the architectures whose parts NIR cannot express.
fn check_supported(model: &Model<'_>) -> Result<(), NirError> {
    if model.arch.encoder == Encoder::Current {
        return Err(NirError::Unsupported(
            "the current encoder (MDC-SAN's, analog stimulations into layer 1) is not exported: \
             the NIR graph takes the spike encoder's spikes",
        ));
    }
    if model.arch.intra {
        return Err(NirError::Unsupported(
            "intra-layer connections (ILC-SAN) are not exported: they add the previous \
             timestep's spikes, which NIR consumers schedule differently",
        ));
    }
    if model.arch.decoder != Decoder::Rate {
        return Err(NirError::Unsupported(
            "membrane decoders (last-mem, mean-mem, max-mem) are not exported: only the \
             spike-count (rate) decoder is described",
        ));
    }
    Ok(())
}

/// The encoder's description, for the `Input` node's metadata.
fn encoder_metadata(model: &Model<'_>) -> Vec<(&'static str, H5)> {
    let h = &model.header;
    let (obs, pop) = (h.obs_dim as usize, h.enc_pop as usize);
    vec![
        ("encoder", text("gaussian-population")),
        (
            "formula",
            text(
                "x_i = tanh(s_i); A_ij = exp(-0.5 * (x_i - mu_ij)^2 / sigma_ij^2); each timestep \
                 V_ij += A_ij, S_ij = [V_ij > threshold], V_ij -= threshold where S_ij = 1 (soft \
                 reset), V = 0 at the start; input index i * pop + j",
            ),
        ),
        ("obs_dim", scalar_i64(obs as i64)),
        ("sensor_dim", scalar_i64(model.sensor_dim() as i64)),
        ("history", scalar_i64(model.control.history as i64)),
        ("pop", scalar_i64(pop as i64)),
        ("mu", matrix_f32(obs, pop, model.enc_mu.to_vec())),
        ("sigma", matrix_f32(obs, pop, model.enc_sigma.to_vec())),
        ("threshold", scalar_f32(h.enc_threshold)),
        ("reset", text("subtract")),
    ]
}

/// The decoder's description, for the `Output` node's metadata.
fn decoder_metadata(model: &Model<'_>) -> Vec<(&'static str, H5)> {
    let h = &model.header;
    let (act, pop) = (h.act_dim as usize, h.dec_pop as usize);
    vec![
        ("decoder", text("population-rate")),
        (
            "formula",
            text(
                "n_kj = spikes of output neuron k * pop + j over the T timesteps; z_k = sum_j \
                 weight_kj * (n_kj / T) + bias_k; a_k = (action_high_k + action_low_k) / 2 + \
                 (action_high_k - action_low_k) / 2 * tanh(z_k)",
            ),
        ),
        ("act_dim", scalar_i64(act as i64)),
        ("pop", scalar_i64(pop as i64)),
        ("timesteps", scalar_i64(h.timesteps as i64)),
        ("weight", matrix_f32(act, pop, model.dec_w.to_vec())),
        ("bias", vec_f32(model.dec_b.to_vec())),
        ("action_low", vec_f32(h.action_low.to_vec())),
        ("action_high", vec_f32(h.action_high.to_vec())),
    ]
}

/// The graph's own metadata: the discretisation, the reset rule and where the actor came from.
fn graph_metadata(model: &Model<'_>) -> Vec<(&'static str, H5)> {
    let h = &model.header;
    let p = &h.neuron;
    let weights = match h.weights {
        snn_core::WeightFormat::F32 => "f32 (as trained)",
        snn_core::WeightFormat::I16 => "i16 dequantised (q * 2^-shift, the deployed values)",
        snn_core::WeightFormat::I8 => "i8 dequantised (q * 2^-shift, the deployed values)",
    };
    let mut m = vec![
        ("source", text("snn-rl spiking actor (docs/nir.md)")),
        ("exporter", text(&crate::version::trainer_version())),
        ("dt", scalar_f64(DT)),
        ("timesteps", scalar_i64(h.timesteps as i64)),
        ("neuron", text(p.kind.name())),
        ("v_decay", scalar_f32(p.v_decay)),
        ("i_decay", scalar_f32(p.i_decay)),
        ("v_threshold", scalar_f32(p.v_th)),
        ("reset", text("hard")),
        ("reset_value", scalar_f32(0.0)),
        ("spike_condition", text("v > v_threshold")),
        (
            "discretisation",
            text(
                "forward Euler at dt: v[t] = (1 - dt/tau) v[t-1] + (dt r / tau) I[t] with \
                 r = tau/dt, so v[t] = v_decay v[t-1] + I[t]; CubaLIF: I[t] = (1 - dt/tau_syn) \
                 I[t-1] + (dt w_in / tau_syn) x[t] with w_in = tau_syn/dt, and the membrane takes \
                 the updated I[t]",
            ),
        ),
        (
            "update_order",
            text(
                "every timestep: the encoder, then each layer in graph order; a spike reaches \
                 the next layer in the same timestep; all state is zero at the start of each \
                 inference of T timesteps",
            ),
        ),
        ("weights", text(weights)),
    ];
    if let Some(pr) = &model.provenance {
        m.push((
            "provenance",
            group(vec![
                ("env", text(pr.env)),
                ("method", text(pr.method)),
                ("run", text(pr.run)),
                ("trainer_version", text(pr.trainer_version)),
                ("steps", scalar_i64(pr.steps as i64)),
                ("seed", scalar_i64(pr.seed as i64)),
                ("eval_return", scalar_f32(pr.eval_return)),
            ]),
        ));
    }
    m
}

/// The `node` group of the file: the NIRGraph of `model`.
fn graph(model: &Model<'_>) -> Result<H5, NirError> {
    check_supported(model)?;
    let h = &model.header;
    let mut nodes = vec![(
        "input".to_string(),
        node(
            "Input",
            vec![("shape", H5::I64(vec![1], vec![h.encoder_neurons() as i64]))],
            encoder_metadata(model),
        ),
    )];
    let last = model.layers.len() - 1;
    for (l, layer) in model.layers.iter().enumerate() {
        let name = if l == last {
            "out".to_string()
        } else {
            format!("hidden{}", l + 1)
        };
        let (i, o) = (layer.inputs, layer.outputs);
        nodes.push((
            format!("{name}_affine"),
            node(
                "Affine",
                vec![
                    (
                        "weight",
                        matrix_f32(o, i, weight_matrix(&layer.weights, i, o)),
                    ),
                    ("bias", vec_f32(layer.bias.to_vec())),
                ],
                vec![],
            ),
        ));
        nodes.push((format!("{name}_neurons"), neuron_node(model, o)?));
    }
    nodes.push((
        "output".to_string(),
        node(
            "Output",
            vec![("shape", H5::I64(vec![1], vec![h.output_neurons() as i64]))],
            decoder_metadata(model),
        ),
    ));
    let edges: Vec<String> = nodes
        .windows(2)
        .flat_map(|w| [w[0].0.clone(), w[1].0.clone()])
        .collect();
    let n_edges = edges.len() / 2;
    Ok(group(vec![
        ("type", text("NIRGraph")),
        ("nodes", H5::Group(nodes)),
        ("edges", H5::Texts(vec![n_edges, 2], edges)),
        ("metadata", group(graph_metadata(model))),
    ]))
}

fn unicode(s: &str) -> Result<hdf5::types::VarLenUnicode, NirError> {
    s.parse().map_err(|_| NirError::NulInString(s.to_string()))
}

/// Writes `value` as `name` in `at`.
fn put(at: &hdf5::Group, name: &str, value: &H5) -> Result<(), NirError> {
    let h5err = |e| NirError::Hdf5 {
        path: PathBuf::from(at.filename()),
        source: e,
    };
    match value {
        H5::Group(children) => {
            let g = at.create_group(name).map_err(h5err)?;
            for (k, v) in children {
                put(&g, k, v)?;
            }
        }
        H5::Text(s) => {
            let s = unicode(s)?;
            at.new_dataset::<hdf5::types::VarLenUnicode>()
                .create(name)
                .and_then(|d| d.write_scalar(&s))
                .map_err(h5err)?
        }
        H5::Texts(shape, v) => {
            let v = v
                .iter()
                .map(|s| unicode(s))
                .collect::<Result<Vec<_>, _>>()?;
            at.new_dataset::<hdf5::types::VarLenUnicode>()
                .shape(shape.clone())
                .create(name)
                .and_then(|d| d.write_raw(&v))
                .map_err(h5err)?
        }
        H5::F32(shape, v) => put_numbers(at, name, shape, v).map_err(h5err)?,
        H5::F64(shape, v) => put_numbers(at, name, shape, v).map_err(h5err)?,
        H5::I64(shape, v) => put_numbers(at, name, shape, v).map_err(h5err)?,
    }
    Ok(())
}

fn put_numbers<T: hdf5::H5Type>(
    at: &hdf5::Group,
    name: &str,
    shape: &[usize],
    v: &[T],
) -> hdf5::Result<()> {
    if shape.is_empty() {
        at.new_dataset::<T>().create(name)?.write_scalar(&v[0])
    } else {
        at.new_dataset::<T>()
            .shape(shape.to_vec())
            .create(name)?
            .write_raw(v)
    }
}

/// Deletes the scratch HDF5 file on every way out, so a failed export leaves nothing behind.
struct Scratch(PathBuf);

impl Drop for Scratch {
    fn drop(&mut self) {
        std::fs::remove_file(&self.0).ok();
    }
}

/// The file's bytes: HDF5 writes only to a path, so it writes a scratch file beside `out`,
/// which is read back and removed.
fn file_bytes(root: &[(&str, H5)], out: &Path) -> Result<Vec<u8>, NirError> {
    use std::sync::atomic::{AtomicU64, Ordering};
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let name = out
        .file_name()
        .map_or("nir".into(), |n| n.to_string_lossy().into_owned());
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let scratch =
        Scratch(out.with_file_name(format!(".{name}.{}.{n}.h5-scratch", std::process::id())));
    let h5err = |e| NirError::Hdf5 {
        path: scratch.0.clone(),
        source: e,
    };
    {
        let file = hdf5::File::create(&scratch.0).map_err(h5err)?;
        for (k, v) in root {
            put(&file, k, v)?;
        }
        file.close().map_err(h5err)?;
    }
    Ok(std::fs::read(&scratch.0)?)
}

/// Writes `model` as a NIR graph to `out`, atomically (the caller decides whether an existing
/// `out` may be replaced); returns the file's size in bytes.
pub fn write(model: &Model<'_>, out: &Path) -> Result<usize, NirError> {
    let root = [("version", text(NIR_VERSION)), ("node", graph(model)?)];
    let bytes = file_bytes(&root, out)?;
    crate::run_dir::write_atomic(out, &bytes)?;
    Ok(bytes.len())
}

#[cfg(test)]
mod tests {
    use super::*;
    use snn_core::{AlignedBuf, WeightFormat, random_spec};

    fn nodes_of(g: &H5) -> Vec<String> {
        let H5::Group(top) = g else {
            panic!("not a group")
        };
        let (_, H5::Group(nodes)) = top.iter().find(|(k, _)| k == "nodes").unwrap() else {
            panic!("no nodes")
        };
        nodes.iter().map(|(k, _)| k.clone()).collect()
    }

    #[test]
    fn a_two_layer_lif_actor_is_a_chain_of_affine_and_lif_nodes() {
        let spec = random_spec(1, NeuronKind::Lif, 3, 2, &[8, 6], 1.0);
        let bytes = spec.to_bytes(WeightFormat::F32).unwrap();
        let buf = AlignedBuf::new(&bytes);
        let model = Model::from_bytes(buf.bytes()).unwrap();
        let g = graph(&model).unwrap();
        assert_eq!(
            nodes_of(&g),
            [
                "input",
                "hidden1_affine",
                "hidden1_neurons",
                "hidden2_affine",
                "hidden2_neurons",
                "out_affine",
                "out_neurons",
                "output"
            ]
        );
    }

    #[test]
    fn quantised_weights_are_transposed_and_dequantised_exactly() {
        let w = [3i16, -5, 7, 1, 0, -2];
        let m = weight_matrix(&Weights::I16 { w: &w, shift: 2 }, 2, 3);
        assert_eq!(m, [0.75, 0.25, -1.25, 0.0, 1.75, -0.5]);
    }

    #[test]
    fn euler_constants_give_back_the_discrete_decay() {
        for d in [0.0f32, 0.5, 0.75, 0.9, 0.999] {
            let tau = tau_of(d, "v_decay").unwrap();
            assert_eq!((1.0 - DT / tau) as f32, d, "decay {d}");
            assert_eq!((DT * (tau / DT) / tau) as f32, 1.0, "input gain at {d}");
        }
        assert!(matches!(
            tau_of(1.0, "v_decay"),
            Err(NirError::NoLeak { name: "v_decay" })
        ));
    }
}
