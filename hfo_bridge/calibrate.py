"""Fixed agent policies in real HFO (`otlpp calibrate` plays the surrogate's calibration
policies here and in the surrogate, so the surrogate's fidelity is a measured figure).

A policy maps (key, 24 HFO features) to a task action, as in `surrogate.calibration`.
"""

import functools
import time

import jax

from hfo_bridge import launcher
from hfo_bridge.env import HFOEnv, ServerDown
from otlpp_jax import task


@functools.partial(jax.jit, static_argnames="policy")
def _act(policy, key, step, features):
    return policy(jax.random.fold_in(key, step), features)


def play_hfo(hfo_root, policy, episodes, teammate="base", seed=0, log_dir="."):
    """Episode records of a fixed `policy` in real HFO (the server replaced if it dies)."""
    root = launcher.check_root(hfo_root)
    hfo_module = launcher.load_hfo_module(root)
    key = jax.random.key(seed)
    records, step, server = [], 0, None
    try:
        while len(records) < episodes:
            if server is None:
                server = launcher.Server(root, teammate, seed=seed, log_dir=log_dir).start()
                env = HFOEnv.connect(server, hfo_module)
            start = time.perf_counter()
            try:
                while True:
                    action = int(_act(policy, key, step, env.features))
                    step += 1
                    _, _, terminated, truncated, info = env.step(action)
                    if terminated or truncated:
                        break
            except ServerDown:
                server.stop()
                server = None
                continue
            records.append(
                {
                    "status": task.Status(info["status"]).name,
                    "steps": info["episode_steps"],
                    "cycles": info["episode_cycles"],
                    "seconds": time.perf_counter() - start,
                }
            )
    finally:
        if server is not None:
            server.stop()
    return records
