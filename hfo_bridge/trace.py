"""Record a short real-HFO trace (features, actions, HFO commands, statuses) for the tests.

`python -m hfo_bridge.trace --hfo-root PATH --out tests/hfo_bridge/data/trace.npz` plays a
seeded random agent (all 11 actions uniformly; with the ball, a kick action half the time)
with each teammate and saves every step; CI checks
the bridge's feature and action mapping against it without HFO.
"""

import argparse
import os
import shutil
import tempfile

import numpy as np

from hfo_bridge import launcher
from hfo_bridge.env import HFOEnv, ServerDown
from otlpp_jax import task

TRIES = 3  # a server that dies while starting is started again
FIELDS = ("features", "next_features", "action", "resolved", "command", "params", "cycles")


def record(hfo_root, teammate, episodes, seed, log_dir):
    """Every step of `episodes` trials of the random agent, as arrays."""
    rng = np.random.default_rng(seed)
    rows = {name: [] for name in (*FIELDS, "status", "episode")}
    with launcher.Server(hfo_root, teammate, seed=seed, log_dir=log_dir) as server:
        env = HFOEnv.connect(server)
        try:
            for episode in range(episodes):
                done = False
                while not done:
                    features = env.features
                    kick = features[task.FEATURE_INDEX["able_to_kick"]] > 0 and rng.random() < 0.5
                    choices = task.KICK_ACTIONS if kick else range(task.NUM_ACTIONS)
                    action = int(rng.choice(choices))
                    _, _, terminated, truncated, info = env.step(action)
                    command, params = info["hfo_action"]
                    done = terminated or truncated
                    padded = np.full(2, np.nan, np.float32)
                    padded[: len(params)] = params
                    values = (features, env.features, action, info["action"], command, padded)
                    for name, value in zip(FIELDS, (*values, info["cycles"]), strict=True):
                        rows[name].append(value)
                    rows["status"].append(info["status"])
                    rows["episode"].append(episode)
        finally:
            env.close()
    return {name: np.asarray(value) for name, value in rows.items()}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--hfo-root", default=os.environ.get("HFO_ROOT"))
    parser.add_argument("--episodes", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    root = launcher.check_root(args.hfo_root)
    logs = tempfile.mkdtemp(prefix="hfo-trace-logs-")
    parts = {}
    for teammate in launcher.TEAMMATES:
        for attempt in range(TRIES):
            try:
                trace = record(root, teammate, args.episodes, args.seed, logs)
                break
            except ServerDown:
                if attempt == TRIES - 1:
                    raise
        trace["teammate"] = np.full(len(trace["action"]), teammate)
        parts[teammate] = trace
    merged = {k: np.concatenate([p[k] for p in parts.values()]) for k in parts["base"]}
    np.savez_compressed(args.out, **merged)
    shutil.rmtree(logs)
    print(f"{len(merged['action'])} steps -> {args.out}")


if __name__ == "__main__":
    main()
