"""The bridge's overhead: server cycles per second through the bridge (policy, action mapping,
the agent's child process) vs the same run with the agent's decisions precomputed and
replayed straight into `hfo.HFOEnvironment` in one process.

`python -m hfo_bridge.overhead --hfo-root PATH --library DIR --episodes 100` plays the
library's first policy through the bridge, records every HFO command it sent, replays them on
a fresh server, alternating the two `--rounds` times; prints and returns both rates.
"""

import argparse
import json
import multiprocessing
import os
import time

from hfo_bridge import agents, launcher, validate
from hfo_bridge.env import HFOEnv


def bridge_run(root, agent, episodes, log_dir):
    """(cycles, seconds, HFO commands) of `episodes` trials played through the bridge."""
    commands, cycles, seconds = [], 0, 0.0
    with launcher.Server(root, "base", log_dir=log_dir) as server:
        env = HFOEnv.connect(server)
        try:
            for _ in range(episodes):
                done = False
                start = time.perf_counter()
                while not done:
                    action = agent.act(env.observe(), env.features)
                    _, _, terminated, truncated, info = env.step(action)
                    done = terminated or truncated
                    commands.extend([info["hfo_action"]] * info["cycles"])
                    cycles += info["cycles"]
                seconds += time.perf_counter() - start
        finally:
            env.close()
    return cycles, seconds, commands


def _replay(conn, root, config_dir, port, team_name, commands, log_path):
    """Child: connect raw HFO and send the precomputed commands, one per cycle, timed."""
    log = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    os.dup2(log, 1)
    os.dup2(log, 2)
    hfo = launcher.load_hfo_module(root)
    env = hfo.HFOEnvironment()
    env.connectToServer(hfo.HIGH_LEVEL_FEATURE_SET, config_dir, port, "localhost", team_name, False)
    start = time.perf_counter()
    for command, params in commands:
        env.act(command, *params)
        env.getState()
        env.step()
    conn.send(time.perf_counter() - start)
    env.act(hfo.QUIT)
    env.step()


def replay_run(root, commands, log_dir):
    """Seconds to send `commands` (one per cycle) from raw HFO, decisions precomputed."""
    context = multiprocessing.get_context("spawn")
    with launcher.Server(root, "base", log_dir=log_dir) as server:
        parent, child = context.Pipe()
        log_path = str(server.log_dir / f"hfo-agent-{server.port}.log")
        args = (child, str(root), server.config_dir, server.port, "base_left", commands, log_path)
        process = context.Process(target=_replay, args=args)
        process.start()
        seconds = parent.recv()
        process.join(timeout=10)
        if process.is_alive():
            process.kill()
    return seconds


def measure(hfo_root, library_dir, episodes, rounds, log_dir):
    """Cycles per second through the bridge and replayed, for each round; the overhead."""
    root = launcher.check_root(hfo_root)
    library, _ = validate.load_library(library_dir)
    agent = agents.PolicyAgent(library.policy(0))
    agent.warmup()
    results = []
    for _ in range(rounds):
        cycles, bridge_seconds, commands = bridge_run(root, agent, episodes, log_dir)
        replay_seconds = replay_run(root, commands, log_dir)
        results.append(
            {
                "cycles": cycles,
                "bridge_cycles_per_s": cycles / bridge_seconds,
                "replay_cycles_per_s": cycles / replay_seconds,
                "overhead": 1.0 - replay_seconds / bridge_seconds,
            }
        )
    total_bridge = sum(r["cycles"] / r["bridge_cycles_per_s"] for r in results)
    total_replay = sum(r["cycles"] / r["replay_cycles_per_s"] for r in results)
    return {"rounds": results, "overhead": 1.0 - total_replay / total_bridge}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--hfo-root", default=os.environ.get("HFO_ROOT"))
    parser.add_argument("--library", required=True)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--log-dir", default="runs/overhead")
    args = parser.parse_args(argv)
    print(
        json.dumps(measure(args.hfo_root, args.library, args.episodes, args.rounds, args.log_dir))
    )


if __name__ == "__main__":
    main()
