"""sfujim/TD3 (main.py + TD3.py, Fujimoto et al. 2018) in JAX on gymnasium's MuJoCo v4 tasks.

An independent TD3 to hold host-trainer's ANN baseline against: other autodiff (JAX), other
optimiser code (optax), other initialisation and RNG, the env itself rather than mujoco-tasks'
reimplementation. Everything else follows sfujim's defaults line by line: 256-256 ReLU actor with
max_action * tanh, twin 256-256 critics on concat(s, a), Adam 3e-4 for both, batch 256,
gamma 0.99, tau 0.005, policy noise 0.2 and clip 0.5 (times max_action), actor and targets every
2nd critic update, 25e3 uniform random actions first, then Gaussian exploration 0.1 * max_action;
`not_done` is 0 only on termination (a time-limit truncation still bootstraps); every 5e3 steps
10 evaluation episodes on a separate env seeded seed + 100 once.

The run folder gets `evals.csv` with host-trainer's columns (step, return_mean, return_std,
episode_len_mean), so the awk lines of docs/RESULTS.md read it as they read a host-trainer run's,
and `config.json` with the arguments and library versions.
"""

import argparse
import csv
import json
import os
import sys
import time
from functools import partial

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import optax


def torch_linear(key, fan_in, fan_out):
    """PyTorch's nn.Linear default init: weight and bias U(-1/sqrt(fan_in), 1/sqrt(fan_in))."""
    kw, kb = jax.random.split(key)
    bound = 1.0 / np.sqrt(fan_in)
    return {
        "w": jax.random.uniform(kw, (fan_in, fan_out), jnp.float32, -bound, bound),
        "b": jax.random.uniform(kb, (fan_out,), jnp.float32, -bound, bound),
    }


def mlp_init(key, sizes):
    keys = jax.random.split(key, len(sizes) - 1)
    return [torch_linear(k, i, o) for k, i, o in zip(keys, sizes[:-1], sizes[1:])]


def mlp(params, x):
    for layer in params[:-1]:
        x = jax.nn.relu(x @ layer["w"] + layer["b"])
    return x @ params[-1]["w"] + params[-1]["b"]


def actor_apply(params, max_action, s):
    return max_action * jnp.tanh(mlp(params, s))


def critic_apply(params, s, a):
    sa = jnp.concatenate([s, a], axis=-1)
    return mlp(params["q1"], sa)[..., 0], mlp(params["q2"], sa)[..., 0]


def soft_update(target, online, tau):
    return jax.tree_util.tree_map(lambda t, o: tau * o + (1.0 - tau) * t, target, online)


class Td3:
    """The learner of sfujim's TD3.py: networks, targets, Adam states and the jitted update."""

    def __init__(self, key, obs_dim, act_dim, max_action, args):
        ka, kc1, kc2 = jax.random.split(key, 3)
        self.max_action = jnp.asarray(max_action, jnp.float32)
        self.actor = mlp_init(ka, [obs_dim, 256, 256, act_dim])
        self.critic = {
            "q1": mlp_init(kc1, [obs_dim + act_dim, 256, 256, 1]),
            "q2": mlp_init(kc2, [obs_dim + act_dim, 256, 256, 1]),
        }
        self.actor_target = self.actor
        self.critic_target = self.critic
        # torch.optim.Adam defaults: betas (0.9, 0.999), eps 1e-8 outside the square root.
        self.opt = optax.adam(3e-4, b1=0.9, b2=0.999, eps=1e-8)
        self.actor_opt = self.opt.init(self.actor)
        self.critic_opt = self.opt.init(self.critic)
        self.hyper = (args.discount, args.tau, args.policy_noise, args.noise_clip)
        self.policy_freq = args.policy_freq
        self.total_it = 0
        self.act = jax.jit(lambda p, s: actor_apply(p, self.max_action, s))
        self.critic_update = jax.jit(self._critic_update)
        self.actor_update = jax.jit(self._actor_update)

    def _critic_update(self, critic, critic_opt, critic_target, actor_target, batch, key):
        discount, _, policy_noise, noise_clip = self.hyper
        s, a, s2, r, not_done = batch
        m = self.max_action
        noise = jnp.clip(
            jax.random.normal(key, a.shape) * policy_noise * m, -noise_clip * m, noise_clip * m
        )
        a2 = jnp.clip(actor_apply(actor_target, m, s2) + noise, -m, m)
        q1t, q2t = critic_apply(critic_target, s2, a2)
        y = jax.lax.stop_gradient(r + not_done * discount * jnp.minimum(q1t, q2t))

        def loss_fn(c):
            q1, q2 = critic_apply(c, s, a)
            return jnp.mean((q1 - y) ** 2) + jnp.mean((q2 - y) ** 2)

        loss, grads = jax.value_and_grad(loss_fn)(critic)
        updates, critic_opt = self.opt.update(grads, critic_opt, critic)
        return optax.apply_updates(critic, updates), critic_opt, loss

    def _actor_update(self, actor, actor_opt, critic, actor_target, critic_target, s):
        _, tau, _, _ = self.hyper

        def loss_fn(p):
            q1, _ = critic_apply(critic, s, actor_apply(p, self.max_action, s))
            return -jnp.mean(q1)

        loss, grads = jax.value_and_grad(loss_fn)(actor)
        updates, actor_opt = self.opt.update(grads, actor_opt, actor)
        actor = optax.apply_updates(actor, updates)
        return (
            actor,
            actor_opt,
            soft_update(critic_target, critic, tau),
            soft_update(actor_target, actor, tau),
            loss,
        )

    def train(self, batch, key):
        self.total_it += 1
        self.critic, self.critic_opt, _ = self.critic_update(
            self.critic, self.critic_opt, self.critic_target, self.actor_target, batch, key
        )
        if self.total_it % self.policy_freq == 0:
            (
                self.actor,
                self.actor_opt,
                self.critic_target,
                self.actor_target,
                _,
            ) = self.actor_update(
                self.actor,
                self.actor_opt,
                self.critic,
                self.actor_target,
                self.critic_target,
                batch[0],
            )


class Replay:
    """sfujim's ReplayBuffer: a ring of 1e6 transitions, minibatches drawn uniformly with replacement."""

    def __init__(self, obs_dim, act_dim, size=1_000_000):
        self.s = np.zeros((size, obs_dim), np.float32)
        self.a = np.zeros((size, act_dim), np.float32)
        self.s2 = np.zeros((size, obs_dim), np.float32)
        self.r = np.zeros(size, np.float32)
        self.nd = np.zeros(size, np.float32)
        self.max, self.ptr, self.size = size, 0, 0

    def add(self, s, a, s2, r, done):
        i = self.ptr
        self.s[i], self.a[i], self.s2[i], self.r[i], self.nd[i] = s, a, s2, r, 1.0 - done
        self.ptr = (i + 1) % self.max
        self.size = min(self.size + 1, self.max)

    def sample(self, rng, n):
        i = rng.integers(0, self.size, size=n)
        return self.s[i], self.a[i], self.s2[i], self.r[i], self.nd[i]


def evaluate(agent, env_name, seed, episodes=10):
    env = gym.make(env_name)
    returns, lengths = [], []
    obs, _ = env.reset(seed=seed + 100)
    for _ in range(episodes):
        total, steps, done = 0.0, 0, False
        while not done:
            a = np.asarray(agent.act(agent.actor, jnp.asarray(obs, jnp.float32)))
            obs, r, term, trunc, _ = env.step(a)
            total += float(r)
            steps += 1
            done = term or trunc
        returns.append(total)
        lengths.append(steps)
        obs, _ = env.reset()
    return float(np.mean(returns)), float(np.std(returns)), float(np.mean(lengths))


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="Hopper-v4")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--start-timesteps", type=int, default=25_000)
    p.add_argument("--max-timesteps", type=int, default=175_000, help="including the random ones")
    p.add_argument("--eval-freq", type=int, default=5_000)
    p.add_argument("--expl-noise", type=float, default=0.1)
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--discount", type=float, default=0.99)
    p.add_argument("--tau", type=float, default=0.005)
    p.add_argument("--policy-noise", type=float, default=0.2)
    p.add_argument("--noise-clip", type=float, default=0.5)
    p.add_argument("--policy-freq", type=int, default=2)
    p.add_argument("--out", required=True, help="run folder (must not exist yet)")
    args = p.parse_args()

    if os.path.exists(args.out):
        sys.exit(f"td3-reference: {args.out} exists; give a new folder")
    os.makedirs(args.out)

    env = gym.make(args.env)
    obs_dim = env.observation_space.shape[0]
    act_dim = env.action_space.shape[0]
    max_action = float(env.action_space.high[0])
    env.action_space.seed(args.seed)
    rng = np.random.default_rng(args.seed)
    key = jax.random.PRNGKey(args.seed)
    key, init_key = jax.random.split(key)
    agent = Td3(init_key, obs_dim, act_dim, max_action, args)
    replay = Replay(obs_dim, act_dim)

    with open(os.path.join(args.out, "config.json"), "w") as f:
        versions = {m.__name__: m.__version__ for m in (jax, optax, gym, np)}
        json.dump({**vars(args), "versions": versions}, f, indent=2)
    evals_path = os.path.join(args.out, "evals.csv")
    evals = open(evals_path, "w", newline="")
    writer = csv.writer(evals)
    writer.writerow(["step", "return_mean", "return_std", "episode_len_mean"])

    def log_eval(t):
        mean, std, length = evaluate(agent, args.env, args.seed)
        writer.writerow([t, mean, std, length])
        evals.flush()
        rate = (t - t_rate[0]) / max(time.time() - t_rate[1], 1e-9)
        t_rate[:] = [t, time.time()]
        print(f"step {t}/{args.max_timesteps}: return {mean:.1f} ± {std:.1f}, {rate:.1f} env steps/s",
              flush=True)

    t_rate = [0, time.time()]
    log_eval(0)
    obs, _ = env.reset(seed=args.seed)
    for t in range(args.max_timesteps):
        if t < args.start_timesteps:
            action = env.action_space.sample()
        else:
            a = np.asarray(agent.act(agent.actor, jnp.asarray(obs, jnp.float32)))
            noise = rng.normal(0.0, max_action * args.expl_noise, size=act_dim)
            action = (a + noise).clip(-max_action, max_action).astype(np.float32)
        obs2, r, term, trunc, _ = env.step(action)
        replay.add(obs, action, obs2, r, float(term))
        obs = obs2
        if t >= args.start_timesteps:
            key, k = jax.random.split(key)
            agent.train(tuple(jnp.asarray(x) for x in replay.sample(rng, args.batch_size)), k)
        if term or trunc:
            obs, _ = env.reset()
        if (t + 1) % args.eval_freq == 0:
            log_eval(t + 1)
    evals.close()


if __name__ == "__main__":
    main()
