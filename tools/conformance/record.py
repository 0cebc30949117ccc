"""Records reference trajectories of the Gymnasium MuJoCo v4 envs for mujoco-tasks' conformance test.

Run through run.sh, which pins mujoco==3.17.0 and gymnasium==1.4.0 in a venv. Each case writes one
gzipped JSON file: the env id and kwargs, and per episode the post-reset qpos/qvel/obs (the Rust replay
injects this state rather than reproducing NumPy's RNG), the float32 actions, and per step obs,
reward, terminated, truncated, qpos and qvel. Every float is written with repr (via json), so it
round-trips exactly.

    record.py --out DIR      write the fixtures
    record.py --timing       print gymnasium env.step() rates (random actions, resets included)
    record.py --check BIN    record fresh episodes (other seeds) of every case, run
                             `BIN env-replay` on them and compare every step exactly
"""

import argparse
import gzip
import json
import os
import subprocess
import sys
import tempfile
import time
import warnings

import gymnasium as gym
import mujoco
import numpy as np

# v4 ids still exist in gymnasium 1.4.0 but warn on every make.
warnings.filterwarnings("ignore", category=DeprecationWarning)

ENVS = ["InvertedDoublePendulum-v4", "Hopper-v4", "Walker2d-v4", "HalfCheetah-v4", "Ant-v4"]

NOTERM = {"terminate_when_unhealthy": False}

# (file stem, env id, kwargs, episodes, max steps recorded per episode, action scale).
# Episodes stop at termination/truncation or after `max steps`; the long noterm cases run into
# the 1000-step TimeLimit, so gymnasium's truncation is part of the fixture. The action scale of
# 1.5 drives actions outside the ctrlrange: MuJoCo clamps ctrl but the ctrl cost uses the raw value.
CASES = [
    ("inverted_double_pendulum", "InvertedDoublePendulum-v4", {}, 20, 1000, 1.0),
    ("hopper", "Hopper-v4", {}, 10, 1000, 1.0),
    ("hopper_out_of_bounds", "Hopper-v4", {}, 5, 1000, 1.5),
    ("hopper_noterm", "Hopper-v4", NOTERM, 1, 1000, 1.0),
    ("walker2d", "Walker2d-v4", {}, 10, 1000, 1.0),
    ("walker2d_noterm", "Walker2d-v4", NOTERM, 1, 1000, 1.0),
    ("half_cheetah", "HalfCheetah-v4", {}, 1, 1000, 1.0),
    ("half_cheetah_short", "HalfCheetah-v4", {}, 3, 60, 1.0),
    ("ant", "Ant-v4", {}, 4, 150, 1.0),
    ("ant_contact_forces", "Ant-v4", {"use_contact_forces": True}, 3, 120, 1.0),
    ("ant_contact_forces_noterm", "Ant-v4", {"use_contact_forces": True, **NOTERM}, 1, 400, 1.0),
]

ACTION_SEED = 123


def floats(a):
    return [float(x) for x in np.asarray(a).ravel()]


def run_episode(env, seed, max_steps, scale):
    """One episode from reset(seed): the post-reset state and obs, the actions, and every step."""
    base = env.unwrapped
    obs, _ = env.reset(seed=seed)
    record = {
        "seed": seed,
        "qpos": floats(base.data.qpos),
        "qvel": floats(base.data.qvel),
        "obs": floats(obs),
        "actions": [],
        "steps": [],
    }
    for _ in range(max_steps):
        action = (env.action_space.sample() * np.float32(scale)).astype(np.float32)
        obs, reward, terminated, truncated, _ = env.step(action)
        record["actions"].append(floats(action))
        record["steps"].append(
            {
                "obs": floats(obs),
                "reward": float(reward),
                "terminated": bool(terminated),
                "truncated": bool(truncated),
                "qpos": floats(base.data.qpos),
                "qvel": floats(base.data.qvel),
            }
        )
        if terminated or truncated:
            break
    return record


def record_case(stem, env_id, kwargs, episodes, max_steps, scale, out_dir):
    env = gym.make(env_id, **kwargs)
    env.action_space.seed(ACTION_SEED)
    eps = [run_episode(env, ep, max_steps, scale) for ep in range(episodes)]
    env.close()
    fixture = {
        "env": env_id,
        "options": kwargs,
        "generator": f"gymnasium {gym.__version__}, mujoco {mujoco.__version__}, numpy {np.__version__}",
        "episodes": eps,
    }
    path = os.path.join(out_dir, f"{stem}.json.gz")
    # mtime=0 keeps the bytes identical across regenerations.
    with gzip.GzipFile(path, "wb", compresslevel=9, mtime=0) as f:
        f.write(json.dumps(fixture, separators=(",", ":")).encode())
    steps = sum(len(e["steps"]) for e in eps)
    print(f"{path}: {episodes} episodes, {steps} steps, {os.path.getsize(path)} bytes")


def timing(steps, envs):
    """gymnasium's env.step() rate, and the rate of the same trajectories with only the physics.

    Rates are per wall second and per CPU second of this process (the steadier figure on a shared
    machine). The physics-only pass replays the recorded actions and reset points through the
    unwrapped env's do_simulation (mj_step x frame_skip + mj_rnePostConstraint) and reset, so its
    states are those of the timed gymnasium pass: it bounds what any wrapper around the same
    libmujoco can reach on one thread.
    """
    print(f"gymnasium {gym.__version__}, mujoco {mujoco.__version__}: env.step() per second, one thread,")
    print(f"random actions, reset on terminated/truncated, {steps} steps, best of 3")
    print("| env | env.step()/s (wall) | env.step()/s (CPU time) | physics only/s (wall) | physics only/s (CPU time) |")
    print("|---|---|---|---|---|")
    for env_id in envs:
        env = gym.make(env_id)
        base = env.unwrapped
        env.action_space.seed(0)
        best = [0.0, 0.0, 0.0, 0.0]
        for rep in range(3):
            actions, dones = [], []
            env.reset(seed=rep)
            t0, c0 = time.perf_counter(), time.process_time()
            for _ in range(steps):
                action = env.action_space.sample()
                _, _, terminated, truncated, _ = env.step(action)
                actions.append(action)
                dones.append(terminated or truncated)
                if terminated or truncated:
                    env.reset()
            t1, c1 = time.perf_counter(), time.process_time()
            env.reset(seed=rep)
            t2, c2 = time.perf_counter(), time.process_time()
            for action, done in zip(actions, dones):
                base.do_simulation(action, base.frame_skip)
                if done:
                    base.reset()
            t3, c3 = time.perf_counter(), time.process_time()
            rates = [steps / (t1 - t0), steps / (c1 - c0), steps / (t3 - t2), steps / (c3 - c2)]
            best = [max(b, r) for b, r in zip(best, rates)]
        env.close()
        print(f"| {env_id} | " + " | ".join(f"{r:.0f}" for r in best) + " |")


def check(binary):
    """Compares `binary env-replay` with fresh gymnasium episodes; returns the number of mismatches."""
    bad = 0
    for stem, env_id, kwargs, episodes, max_steps, scale in CASES:
        env = gym.make(env_id, **kwargs)
        env.action_space.seed(ACTION_SEED + 1)
        case_steps, case_bad = 0, 0
        for ep in range(episodes):
            rec = run_episode(env, 1000 + ep, max_steps, scale)
            path = os.path.abspath(f"{stem}-{ep}.json")
            with open(path, "w") as f:
                json.dump({"qpos": rec["qpos"], "qvel": rec["qvel"], "actions": rec["actions"], "options": kwargs}, f)
            out = subprocess.run([binary, "env-replay", "--env", env_id, "--input", path],
                                 check=True, capture_output=True, text=True).stdout.splitlines()
            got = [json.loads(line) for line in out]
            want = [{k: s[k] for k in ("obs", "reward", "terminated", "truncated")} for s in rec["steps"]]
            # Without a terminal step the replay runs all actions, so the lengths agree either way.
            mismatches = sum(g != w for g, w in zip(got, want)) + abs(len(got) - len(want))
            case_steps += len(want)
            case_bad += mismatches
        env.close()
        bad += case_bad
        print(f"{stem}: {episodes} episodes, {case_steps} steps, {case_bad} mismatching")
    print("all steps identical" if bad == 0 else f"{bad} mismatching steps")
    return 1 if bad else 0


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", help="directory for the fixtures")
    parser.add_argument("--timing", action="store_true", help="print gymnasium step rates instead")
    parser.add_argument("--check", metavar="BIN", help="compare BIN env-replay with fresh episodes")
    parser.add_argument("--steps", type=int, default=20000, help="steps per timing run")
    parser.add_argument("--env", choices=ENVS, help="time only this env")
    args = parser.parse_args()
    if not (args.timing or args.out or args.check):
        parser.error("one of --out DIR, --timing, --check BIN is required")
    out = os.path.abspath(args.out) if args.out else None
    binary = os.path.abspath(args.check) if args.check else None
    # MuJoCo appends its warnings (half_cheetah's deprecated settotalmass) to ./MUJOCO_LOG.TXT,
    # and --check writes its replay inputs to the working directory: both go to a scratch dir.
    home = os.getcwd()
    with tempfile.TemporaryDirectory(prefix="conformance-") as scratch:
        os.chdir(scratch)
        try:
            if args.timing:
                timing(args.steps, [args.env] if args.env else ENVS)
                return 0
            if binary:
                return check(binary)
            os.makedirs(out, exist_ok=True)
            for case in CASES:
                record_case(*case, out)
            return 0
        finally:
            os.chdir(home)


if __name__ == "__main__":
    sys.exit(main())
