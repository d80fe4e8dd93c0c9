#!/usr/bin/env python3
"""Record reference trajectories of Gymnasium's InvertedPendulum-v5 for perch's parity test.

Writes tests/data/gym_inverted_pendulum_v5.jsonl, which trainer/tests/gym_parity.rs replays
through perch's own environment (same initial state via set_state, same actions) and compares
step by step: observations to 1e-9, reward/terminated/truncated exactly.

With `--task inverted-double-pendulum` it writes tests/data/gym_inverted_double_pendulum_v5.jsonl
instead (InvertedDoublePendulum-v5; episodes also carry "obs0", the reset observation, since
that task's observation is not its state), and with `--task hopper`
tests/data/gym_hopper_v5.jsonl (Hopper-v5, likewise with "obs0"; its actions have three
entries, so each is a list), replayed by the same test.

Regenerate (from the repository root; the venv lives outside the repo):

    python3 -m venv /tmp/gymvenv
    /tmp/gymvenv/bin/pip install gymnasium imageio packaging mujoco==3.17.0  # envs.mujoco needs the two
    /tmp/gymvenv/bin/python scripts/gym_reference.py            # or: ... --out PATH
    /tmp/gymvenv/bin/python scripts/gym_reference.py --task inverted-double-pendulum
    /tmp/gymvenv/bin/python scripts/gym_reference.py --task hopper

The output is deterministic for a given gymnasium/mujoco version (the header line records
them; made with gymnasium 1.4.0 and mujoco 3.17.0).

File format: JSON lines. Line 1 is a header {"kind": "header", ...}. Every further line is
one episode:

    {"kind": "episode", "name": str, "seed": int,
     "qpos0": [2 floats], "qvel0": [2 floats],      # state after env.reset(seed=seed)
     "actions": [float, ...],                         # one per step, applied as float64
     "obs": [[4 floats], ...], "reward": [float, ...],
     "terminated": [bool, ...], "truncated": [bool, ...]}

Floats are written with Python's repr (shortest round-trip form), so they parse back to the
same float64. Each episode runs until terminated or truncated. Episodes:

- "uniform": actions uniform on [-5, 5], mostly outside the [-3, 3] control range, so
  MuJoCo's clamping is exercised; terminates within a few dozen steps.
- "extremes": a fixed cycle of out-of-range and boundary actions (+-5, +-3, +-10, 0, ...).
- "zero": zero action; the tilted pole falls.
- "lqr": a discrete LQR balancing controller (designed below from MuJoCo's own finite-
  difference linearisation) plus small noise and a few +-5 kicks; runs to truncation at 1000.
- "lqr-then-drift": the same controller for 300 steps, then a constant push of 0.4 until the
  pole falls (a long episode that ends in termination).
- "lqr-to-wall": the controller steering the cart slowly towards x = 1.5, beyond the slider's
  limit, so the joint-limit constraint acts.
"""

import argparse
import json
import pathlib

import gymnasium as gym
import mujoco
import numpy as np

ENV_ID = "InvertedPendulum-v5"
SEEDS = [0, 1, 2]
BALANCED_ANGLE = -0.0016667  # rest angle of the tilted pole (see the task notes)


def lqr_gain(model: mujoco.MjModel, frame_skip: int) -> np.ndarray:
    """Discrete LQR gain K (u = -K (s - s*)) for one env step of `frame_skip` MuJoCo steps,
    about the pendulum's balanced state s*."""
    s_star = np.array([0.0, BALANCED_ANGLE, 0.0, 0.0])
    return state_lqr_gain(model, frame_skip, [1.0, 10.0, 0.1, 0.1], s_star)


def run_episode(env, seed, name, policy):
    """Resets with `seed`, then applies policy(t, obs) until the episode ends."""
    return record_episode(env, seed, name, policy, by_state=False)


def record_episode(env, seed, name, policy, by_state):
    """Resets with `seed`, then applies policy(t, x) until the episode ends, where x is the
    observation, or with `by_state` the state (qpos, qvel); a record of the latter also
    holds the reset observation ("obs0"), which is then not the state."""
    obs, _ = env.reset(seed=seed)
    data = env.unwrapped.data
    record = {
        "kind": "episode",
        "name": name,
        "seed": seed,
        "qpos0": [float(v) for v in data.qpos],
        "qvel0": [float(v) for v in data.qvel],
    }
    if by_state:
        record["obs0"] = [float(v) for v in obs]
    else:
        assert list(obs) == record["qpos0"] + record["qvel0"]
    record.update({"actions": [], "obs": [], "reward": [], "terminated": [], "truncated": []})
    t = 0
    while True:
        x = np.concatenate([data.qpos, data.qvel]) if by_state else obs
        action = np.atleast_1d(np.asarray(policy(t, x), dtype=np.float64))
        obs, reward, terminated, truncated, _ = env.step(action)
        # One action entry is written as a number, several as a list.
        record["actions"].append(float(action[0]) if action.size == 1 else
                                 [float(u) for u in action])
        record["obs"].append([float(v) for v in obs])
        record["reward"].append(float(reward))
        record["terminated"].append(bool(terminated))
        record["truncated"].append(bool(truncated))
        t += 1
        if terminated or truncated:
            return record


def state_lqr_gain(model, frame_skip, q_diag, s_star=None, r=1.0, eps=1e-6):
    """Discrete LQR gain K on the full state (qpos, qvel) about `s_star` (default: the rest
    state), for one env step of `frame_skip` MuJoCo steps. The linearisation is by central
    differences of the env step itself (mjd_transitionFD does not support RK4)."""
    data = mujoco.MjData(model)
    nq, nv = model.nq, model.nv
    n = nq + nv

    def env_step(s, u):
        mujoco.mj_resetData(model, data)
        data.qpos[:] = s[:nq]
        data.qvel[:] = s[nq:]
        data.ctrl[:] = u
        for _ in range(frame_skip):
            mujoco.mj_step(model, data)
        return np.concatenate([data.qpos, data.qvel])

    zero = np.zeros(n) if s_star is None else np.asarray(s_star)
    ak = np.zeros((n, n))
    for i in range(n):
        d = np.zeros(n)
        d[i] = eps
        ak[:, i] = (env_step(zero + d, [0.0]) - env_step(zero - d, [0.0])) / (2 * eps)
    bk = ((env_step(zero, [eps]) - env_step(zero, [-eps])) / (2 * eps)).reshape(n, 1)
    q = np.diag(q_diag)
    rr = np.array([[r]])
    p = q.copy()
    for _ in range(20000):
        k = np.linalg.solve(rr + bk.T @ p @ bk, bk.T @ p @ ak)
        p_next = q + ak.T @ p @ (ak - bk @ k)
        if np.max(np.abs(p_next - p)) < 1e-12 * np.max(np.abs(p)):
            p = p_next
            break
        p = p_next
    return np.linalg.solve(rr + bk.T @ p @ bk, bk.T @ p @ ak)


def run_state_episode(env, seed, name, policy):
    """Like run_episode, for a task whose observation is not its state: policy(t, state)
    reads (qpos, qvel); the record holds the reset state and every observation."""
    return record_episode(env, seed, name, policy, by_state=True)


def double_pendulum_episodes():
    """InvertedDoublePendulum-v5: random and out-of-range actions, zero action, and a
    state-feedback LQR that keeps both poles up for the whole 1,000 steps (with noise and
    kicks), then variants that drift off and that drive the cart into the slider's limit."""
    env = gym.make("InvertedDoublePendulum-v5")
    frame_skip = env.unwrapped.frame_skip
    gain = state_lqr_gain(env.unwrapped.model, frame_skip, [1.0, 100.0, 100.0, 1.0, 1.0, 1.0])

    def lqr(state, set_point=0.0):
        s = np.asarray(state).copy()
        s[0] -= set_point
        return -(gain @ s)[0]

    episodes = []
    for seed in SEEDS:
        rng = np.random.default_rng(3000 + seed)
        episodes.append(run_state_episode(env, seed, "uniform", lambda t, s: rng.uniform(-2.0, 2.0)))
        cycle = [1.0, -1.0, 2.0, -2.0, 0.0, 0.5, -0.5, 1.0000001, -1e6, 1e6]
        episodes.append(run_state_episode(env, seed, "extremes",
                                          lambda t, s: cycle[(t + seed) % len(cycle)]))
        episodes.append(run_state_episode(env, seed, "zero", lambda t, s: 0.0))
    kicks = {150: 0.25, 450: -0.25, 750: 0.25}
    for seed in SEEDS[:2]:
        rng = np.random.default_rng(4000 + seed)
        episodes.append(run_state_episode(
            env, seed, "lqr", lambda t, s: kicks.get(t, lqr(s) + rng.normal(0.0, 0.02))))
    episodes.append(run_state_episode(
        env, SEEDS[0], "lqr-then-drift", lambda t, s: lqr(s) if t < 300 else 0.2))
    episodes.append(run_state_episode(
        env, SEEDS[1], "lqr-to-wall", lambda t, s: lqr(s, min(1.5, 0.002 * t))))
    return episodes


def hopper_episodes():
    """Hopper-v5: random and out-of-range actions and zero action (falls within a few dozen
    steps); a joint PD controller that keeps it standing for the whole 1,000 steps (with
    noise and kicks); the same controller with a foot torque growing from step 300 that
    topples it late in an episode; and periodic joint torques that make it hop and fall (contacts of the
    foot and the body with the floor)."""
    env = gym.make("Hopper-v5")

    def stand(state):
        q, v = state[:6], state[6:]
        return -5.0 * q[3:] - 0.5 * v[3:]

    episodes = []
    for seed in SEEDS:
        rng = np.random.default_rng(5000 + seed)
        episodes.append(run_state_episode(env, seed, "uniform",
                                          lambda t, s: rng.uniform(-1.5, 1.5, size=3)))
        cycle = [1.0, -1.0, 2.0, -2.0, 0.0, 0.5, -0.5, 1.0000001, -1e6, 1e6]
        episodes.append(run_state_episode(
            env, seed, "extremes",
            lambda t, s: [cycle[(t + seed + k) % len(cycle)] for k in range(3)]))
        episodes.append(run_state_episode(env, seed, "zero", lambda t, s: [0.0, 0.0, 0.0]))
    kicks = {150: [0.8, 0.0, 0.0], 450: [0.0, -0.8, 0.0], 750: [0.0, 0.0, 0.8]}
    for seed in SEEDS[:2]:
        rng = np.random.default_rng(6000 + seed)
        episodes.append(run_state_episode(
            env, seed, "stand",
            lambda t, s: kicks.get(t, stand(s) + rng.normal(0.0, 0.05, size=3))))
    episodes.append(run_state_episode(
        env, SEEDS[0], "stand-then-push",
        lambda t, s: stand(s) + [0.0, 0.0, max(0.0, 0.002 * (t - 300))]))
    episodes.append(run_state_episode(
        env, SEEDS[1], "hop",
        lambda t, s: [0.8 * np.sin(2 * np.pi * t / 25 + k) for k in range(3)]))
    return episodes


def write(path, env_id, episodes):
    for ep in episodes:
        last = len(ep["actions"])
        kind = "truncated" if ep["truncated"][-1] else "terminated"
        print(f"{env_id} {ep['name']:>15} seed {ep['seed']}: {last:4d} steps, {kind}, "
              f"return {sum(ep['reward'])}")
    header = {
        "kind": "header",
        "env": env_id,
        "gymnasium": gym.__version__,
        "mujoco": mujoco.__version__,
        "generator": "scripts/gym_reference.py",
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w") as f:
        for line in [header] + episodes:
            f.write(json.dumps(line, separators=(",", ":")) + "\n")
    print(f"wrote {path} ({path.stat().st_size} bytes)")


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    root = pathlib.Path(__file__).resolve().parent.parent
    data = root / "tests" / "data"
    parser.add_argument("--task",
                        choices=["inverted-pendulum", "inverted-double-pendulum", "hopper"],
                        default="inverted-pendulum")
    parser.add_argument("--out", type=pathlib.Path, default=None)
    args = parser.parse_args()
    if args.task == "inverted-double-pendulum":
        episodes = double_pendulum_episodes()
        assert any(ep["truncated"][-1] and not ep["terminated"][-1] for ep in episodes)
        assert any(ep["terminated"][-1] and len(ep["actions"]) > 300 for ep in episodes)
        write(args.out or data / "gym_inverted_double_pendulum_v5.jsonl",
              "InvertedDoublePendulum-v5", episodes)
        return
    if args.task == "hopper":
        episodes = hopper_episodes()
        assert any(ep["truncated"][-1] and not ep["terminated"][-1] for ep in episodes)
        assert any(ep["terminated"][-1] and len(ep["actions"]) > 300 for ep in episodes)
        write(args.out or data / "gym_hopper_v5.jsonl", "Hopper-v5", episodes)
        return
    args.out = args.out or data / "gym_inverted_pendulum_v5.jsonl"

    env = gym.make(ENV_ID)
    frame_skip = env.unwrapped.frame_skip
    gain = lqr_gain(env.unwrapped.model, frame_skip)
    target = np.array([0.0, BALANCED_ANGLE, 0.0, 0.0])

    def lqr(obs):
        return -(gain @ (np.asarray(obs) - target))[0]

    episodes = []
    for seed in SEEDS:
        rng = np.random.default_rng(1000 + seed)  # the actions' own stream, not the env's
        episodes.append(run_episode(env, seed, "uniform", lambda t, o: rng.uniform(-5.0, 5.0)))
        cycle = [5.0, -5.0, 3.0, -3.0, 10.0, -10.0, 0.0, 2.5, -2.5, 3.0000001, -1e6]
        episodes.append(run_episode(env, seed, "extremes",
                                    lambda t, o: cycle[(t + seed) % len(cycle)]))
        episodes.append(run_episode(env, seed, "zero", lambda t, o: 0.0))

    kicks = {100: 5.0, 400: -5.0, 700: 5.0}
    for seed in SEEDS[:2]:
        rng = np.random.default_rng(2000 + seed)
        episodes.append(run_episode(
            env, seed, "lqr",
            lambda t, o: kicks.get(t, lqr(o) + rng.normal(0.0, 0.05))))
    episodes.append(run_episode(
        env, SEEDS[0], "lqr-then-drift", lambda t, o: lqr(o) if t < 300 else 0.4))
    def to_wall(t, obs):  # set point ramping at 0.1 m/s to 1.5 m, beyond the 1 m limit
        set_point = np.array([min(1.5, 0.004 * t), 0.0, 0.0, 0.0])
        return lqr(np.asarray(obs) - set_point)

    episodes.append(run_episode(env, SEEDS[1], "lqr-to-wall", to_wall))

    for ep in episodes:
        last = len(ep["actions"])
        kind = "truncated" if ep["truncated"][-1] else "terminated"
        print(f"{ep['name']:>15} seed {ep['seed']}: {last:4d} steps, {kind}, "
              f"return {sum(ep['reward'])}")
    assert any(ep["truncated"][-1] and not ep["terminated"][-1] for ep in episodes)
    assert any(ep["terminated"][-1] and len(ep["actions"]) > 300 for ep in episodes)

    header = {
        "kind": "header",
        "env": ENV_ID,
        "gymnasium": gym.__version__,
        "mujoco": mujoco.__version__,
        "generator": "scripts/gym_reference.py",
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with args.out.open("w") as f:
        for line in [header] + episodes:
            f.write(json.dumps(line, separators=(",", ":")) + "\n")
    print(f"wrote {args.out} ({args.out.stat().st_size} bytes)")


if __name__ == "__main__":
    main()
