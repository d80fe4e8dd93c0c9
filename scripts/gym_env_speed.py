#!/usr/bin/env python3
"""Gymnasium's environment steps per second for perch's tasks, measured as perch's
`cargo bench -p perch-tasks --features mujoco --bench env` measures its own: steps with a
fixed smooth action pattern inside the action bounds (actuator i at 0.8 * sin(2 pi t / 25 + i)
of its half-range around the centre), resetting when an episode ends. The environments are
what `gymnasium.make` returns (with its wrappers), stepped from Python.

Run (with gymnasium and mujoco installed, see scripts/gym_reference.py):

    python3 scripts/gym_env_speed.py [--steps 20000] [--repeats 5]

Prints, per task, the best of the repeats in steps per second.
"""

import argparse
import time

import gymnasium as gym
import numpy as np

TASKS = {
    "inverted-pendulum": "InvertedPendulum-v5",
    "inverted-double-pendulum": "InvertedDoublePendulum-v5",
    "hopper": "Hopper-v5",
}


def rate(env_id, steps):
    env = gym.make(env_id)
    low, high = env.action_space.low.astype(np.float64), env.action_space.high.astype(np.float64)
    centre, half = 0.5 * (low + high), 0.4 * (high - low)
    phases = np.arange(low.size, dtype=np.float64)
    seed = 0
    env.reset(seed=seed)
    start = time.perf_counter()
    for t in range(steps):
        action = centre + half * np.sin(2 * np.pi * t / 25 + phases)
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            seed += 1
            env.reset(seed=seed)
    return steps / (time.perf_counter() - start)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    for name, env_id in TASKS.items():
        best = max(rate(env_id, args.steps) for _ in range(args.repeats))
        print(f"{name:<26} {env_id:<26} {best:10.0f} steps/s")


if __name__ == "__main__":
    main()
