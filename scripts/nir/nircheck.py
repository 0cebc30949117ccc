"""Checks a NIR graph written by `host-trainer export --format nir` (docs/nir.md).

    nircheck.py FILE.nir                         load with `nir.read` and validate the mapping
    nircheck.py FILE.nir --reference REF.json    also run the graph and compare with the project

Loading uses only the `nir` package (with its type checking). Validation checks what docs/nir.md
promises: the node chain Input -> (Affine -> LIF | CubaLIF)... -> Output, consistent shapes, zero
leak and reset potentials, Euler constants that give back the discrete decays exactly, unit input
gains, and the encoder and decoder metadata.

With a reference (written by host-trainer's tests: observations, the f32 path's encoder spikes,
output-population spike counts and actions) the graph is run from the NIR parameters alone, in
float32 with the f32 path's summation order, so the counts must agree exactly; the encoder and
decoder are then rebuilt from the metadata and compared too. A JSON summary goes to stdout; the
exit status is 1 when a check fails.

Also imported by snntorch_check.py, which runs the same graph in snnTorch.
"""

import argparse
import json
import sys

import nir
import numpy as np

F32 = np.float32


class CheckError(Exception):
    """A promise of docs/nir.md that the file breaks."""


def require(cond, msg):
    if not cond:
        raise CheckError(msg)


def chain(graph):
    """Node names from the Input to the Output; the edges must form exactly that path."""
    succ = {}
    for a, b in graph.edges:
        require(a not in succ, f"node {a!r} has more than one successor")
        succ[a] = b
    inputs = [k for k, n in graph.nodes.items() if isinstance(n, nir.Input)]
    require(len(inputs) == 1, f"expected one Input node, found {inputs}")
    order = [inputs[0]]
    while order[-1] in succ:
        order.append(succ[order[-1]])
        require(len(order) <= len(graph.nodes), "the edges form a cycle")
    require(len(order) == len(graph.nodes), "not every node is on the Input-Output path")
    require(isinstance(graph.nodes[order[-1]], nir.Output), "the path does not end at the Output")
    return order


def uniform(x, what):
    x = np.asarray(x)
    require(x.size > 0 and np.all(x == x.flat[0]), f"{what} is not the same for every neuron")
    return x.flat[0]


def validate(graph, version=None):
    """Checks the graph against docs/nir.md; returns the network as plain numpy arrays."""
    if version is not None:
        require(version == "1.0.8", f"file version {version!r}, expected '1.0.8'")
    meta = graph.metadata
    for key in ["dt", "timesteps", "neuron", "v_decay", "i_decay", "v_threshold", "reset",
                "reset_value", "spike_condition", "discretisation", "update_order", "weights"]:
        require(key in meta, f"graph metadata lacks {key!r}")
    require(meta["reset"] == "hard", "the hidden layers' reset must be recorded as hard")
    require(meta["spike_condition"] == "v > v_threshold", "unexpected spike condition")
    dt = float(meta["dt"])
    kind = meta["neuron"]
    require(kind in ("lif", "clif"), f"unknown neuron kind {kind!r}")
    node_type = nir.LIF if kind == "lif" else nir.CubaLIF
    v_decay, i_decay = F32(meta["v_decay"]), F32(meta["i_decay"])
    v_th, v_reset = F32(meta["v_threshold"]), F32(meta["reset_value"])

    order = chain(graph)
    nodes = [graph.nodes[k] for k in order]
    inner = nodes[1:-1]
    require(len(inner) >= 2 and len(inner) % 2 == 0, "expected (Affine, neuron) pairs")
    layers = []
    width = int(nodes[0].input_type["input"][0])
    for aff, neu, name in zip(inner[0::2], inner[1::2], order[2::2]):
        require(isinstance(aff, nir.Affine), f"expected an Affine before {name!r}")
        require(isinstance(neu, node_type), f"{name!r} is {type(neu).__name__}, expected {node_type.__name__}")
        w, b = np.asarray(aff.weight), np.asarray(aff.bias)
        require(w.dtype == F32 and b.dtype == F32, f"{name!r}: weights must be float32")
        require(w.ndim == 2 and w.shape[1] == width, f"{name!r}: weight shape {w.shape}, input width {width}")
        n = w.shape[0]
        require(b.shape == (n,), f"{name!r}: bias shape {b.shape}")
        require(np.all(neu.v_leak == 0), f"{name!r}: v_leak must be 0")
        require(np.all(neu.v_reset == v_reset), f"{name!r}: v_reset differs from reset_value")
        require(uniform(neu.v_threshold, "v_threshold") == v_th, f"{name!r}: threshold differs")
        tau = neu.tau if kind == "lif" else neu.tau_mem
        beta = F32(1.0 - dt / uniform(tau, "tau"))
        require(beta == v_decay, f"{name!r}: 1 - dt/tau = {beta}, v_decay = {v_decay}")
        gain = F32(dt * uniform(neu.r, "r") / uniform(tau, "tau"))
        require(gain == 1, f"{name!r}: input gain dt*r/tau = {gain}, expected 1")
        layer = {"name": name, "w": w, "b": b, "beta": beta, "alpha": None}
        if kind == "clif":
            alpha = F32(1.0 - dt / uniform(neu.tau_syn, "tau_syn"))
            require(alpha == i_decay, f"{name!r}: 1 - dt/tau_syn = {alpha}, i_decay = {i_decay}")
            gain = F32(dt * uniform(neu.w_in, "w_in") / uniform(neu.tau_syn, "tau_syn"))
            require(gain == 1, f"{name!r}: synaptic gain dt*w_in/tau_syn = {gain}, expected 1")
            layer["alpha"] = alpha
        layers.append(layer)
        width = n
    out_shape = int(nodes[-1].output_type["output"][0])
    require(out_shape == width, f"Output shape {out_shape}, last layer {width}")

    enc = nodes[0].metadata
    for key in ["encoder", "mu", "sigma", "threshold", "reset", "obs_dim", "pop"]:
        require(key in enc, f"Input metadata lacks {key!r}")
    require(enc["encoder"] == "gaussian-population" and enc["reset"] == "subtract", "unknown encoder")
    mu, sigma = np.asarray(enc["mu"], F32), np.asarray(enc["sigma"], F32)
    obs_dim, pop = int(enc["obs_dim"]), int(enc["pop"])
    require(mu.shape == sigma.shape == (obs_dim, pop), f"encoder fields {mu.shape}, {sigma.shape}")
    require(obs_dim * pop == layers[0]["w"].shape[1], "encoder size differs from the first Affine")

    dec = nodes[-1].metadata
    for key in ["decoder", "weight", "bias", "action_low", "action_high", "timesteps", "pop"]:
        require(key in dec, f"Output metadata lacks {key!r}")
    require(dec["decoder"] == "population-rate", "unknown decoder")
    dw, db = np.asarray(dec["weight"], F32), np.asarray(dec["bias"], F32)
    act, dpop = dw.shape
    require(db.shape == (act,) and act * dpop == width, "decoder sizes differ from the output population")
    require(int(dec["timesteps"]) == int(meta["timesteps"]), "decoder T differs from the graph's")
    return {
        "order": order,
        "kind": kind,
        "dt": dt,
        "timesteps": int(meta["timesteps"]),
        "v_th": v_th,
        "v_reset": v_reset,
        "layers": layers,
        "encoder": {"mu": mu, "sigma": sigma, "threshold": F32(enc["threshold"])},
        "decoder": {
            "w": dw,
            "b": db,
            "low": np.asarray(dec["action_low"], F32),
            "high": np.asarray(dec["action_high"], F32),
        },
    }


def encode(net, obs):
    """The encoder from the Input metadata: spikes (B, T, neurons) as float32 0/1."""
    e = net["encoder"]
    x = np.tanh(np.asarray(obs, F32))
    d = x[:, :, None] - e["mu"][None]
    a = np.exp(F32(-0.5) * (d * d) / (e["sigma"] * e["sigma"])).reshape(len(obs), -1)
    v = np.zeros_like(a)
    out = np.zeros((len(obs), net["timesteps"], a.shape[1]), F32)
    for t in range(net["timesteps"]):
        v = v + a
        s = v > e["threshold"]
        v = np.where(s, v - e["threshold"], v)
        out[:, t] = s
    return out


def run_graph(net, spikes):
    """Runs the graph on encoder spikes (B, T, n): output counts and, per observation, the
    smallest |v - v_threshold| any neuron reached (how close a spike was to going the other way).

    Forward Euler at dt with the file's constants, in float32. Each Affine sums its inputs in
    ascending order from zero and then adds the bias, as the project's f32 path does, so the
    result is that path's bit for bit.
    """
    b_sz, steps, _ = spikes.shape
    layers = net["layers"]
    v = [np.zeros((b_sz, l["w"].shape[0]), F32) for l in layers]
    c = [np.zeros_like(x) for x in v]
    counts = np.zeros((b_sz, layers[-1]["w"].shape[0]), np.int64)
    margin = np.full(b_sz, np.inf)
    for t in range(steps):
        x = spikes[:, t]
        for i, l in enumerate(layers):
            acc = np.zeros((b_sz, l["w"].shape[0]), F32)
            for j in np.flatnonzero(x.any(axis=0)):
                # x is 0 or 1: adding 0 * w leaves acc as it is, so this is the event-driven sum.
                acc += x[:, j : j + 1] * l["w"][None, :, j]
            cur = l["b"][None, :] + acc
            if l["alpha"] is not None:
                c[i] = l["alpha"] * c[i] + cur
                cur = c[i]
            h = l["beta"] * v[i] + cur
            margin = np.minimum(margin, np.abs(h.astype(np.float64) - net["v_th"]).min(axis=1))
            s = h > net["v_th"]
            v[i] = np.where(s, net["v_reset"], h).astype(F32)
            x = s.astype(F32)
        counts += x.astype(np.int64)
    return counts, margin


def decode(net, counts):
    """The decoder from the Output metadata: actions from output-population spike counts."""
    d = net["decoder"]
    act, pop = d["w"].shape
    t = F32(net["timesteps"])
    counts = np.asarray(counts, F32).reshape(len(counts), act, pop)
    z = np.zeros((len(counts), act), F32)
    for j in range(pop):
        z = z + d["w"][None, :, j] * (counts[:, :, j] / t)
    z = z + d["b"]
    centre, half = F32(0.5) * (d["low"] + d["high"]), F32(0.5) * (d["high"] - d["low"])
    return centre + half * np.tanh(z)


def load_reference(path, net):
    """The project's side: observations, encoder spikes (B, T, n), counts and actions."""
    with open(path) as f:
        ref = json.load(f)
    obs = np.asarray(ref["observations"], F32)
    n_in = net["layers"][0]["w"].shape[1]
    spikes = np.zeros((len(obs), net["timesteps"], n_in), F32)
    for b, per_t in enumerate(ref["encoder_spikes"]):
        for t, idx in enumerate(per_t):
            spikes[b, t, idx] = 1
    return obs, spikes, np.asarray(ref["counts"], np.int64), np.asarray(ref["actions"], F32)


def compare(net, ref_path):
    """Runs the graph on the reference's inputs; the summary and the list of failed checks."""
    obs, spikes, counts, actions = load_reference(ref_path, net)
    got, margin = run_graph(net, spikes)
    exact = np.all(got == counts, axis=1)
    own_spikes = encode(net, obs)
    enc_differs = np.any(own_spikes != spikes, axis=(1, 2))
    own_counts, _ = run_graph(net, own_spikes)
    own_exact = np.all(own_counts == counts, axis=1)
    half = F32(0.5) * np.abs(net["decoder"]["high"] - net["decoder"]["low"])
    act_err = float(np.max(np.abs(decode(net, counts) - actions) / half))
    summary = {
        "observations": int(len(obs)),
        "graph_exact_observations": int(exact.sum()),
        "graph_count_differences": int(np.abs(got - counts).sum()),
        "output_spikes": int(counts.sum()),
        "output_firing_rate": float(counts.mean() / net["timesteps"]),
        "median_threshold_margin": float(np.median(margin)),
        "metadata_encoder_differing_observations": int(enc_differs.sum()),
        "end_to_end_exact_observations": int(own_exact.sum()),
        "decoder_max_action_error_over_half_range": act_err,
    }
    failed = []
    if not exact.all():
        b = int(np.flatnonzero(~exact)[0])
        failed.append(f"graph counts differ from the f32 path on {int((~exact).sum())} observations "
                      f"(first: {b}, got {got[b].tolist()}, expected {counts[b].tolist()})")
    # tanh and exp may differ from libm's by an ulp, which moves a spike only rarely.
    if enc_differs.sum() > 0.01 * len(obs):
        failed.append(f"the metadata encoder differs on {int(enc_differs.sum())} observations")
    if act_err > 1e-5:
        failed.append(f"the metadata decoder's actions differ by {act_err} of the half range")
    if counts.sum() == 0:
        failed.append("the output population never fires: the comparison proves nothing")
    return summary, failed


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("file")
    p.add_argument("--reference", help="JSON written by host-trainer's nir_export test")
    args = p.parse_args()
    try:
        graph = nir.read(args.file)
        net = validate(graph, nir.serialization.read_version(args.file))
        summary = {
            "file": args.file,
            "nodes": {k: type(graph.nodes[k]).__name__ for k in net["order"]},
            "neuron": net["kind"],
            "dt": net["dt"],
            "timesteps": net["timesteps"],
            "metadata": sorted(graph.metadata),
        }
        failed = []
        if args.reference:
            s, failed = compare(net, args.reference)
            summary.update(s)
    except CheckError as e:
        failed, summary = [str(e)], {"file": args.file}
    summary["failed"] = failed
    print(json.dumps(summary, indent=1))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
