"""The bridge's overhead: server cycles per second through the bridge (policy, action mapping,
HFO's client in-process, as validation workers run fixed policies) vs the same run with the
agent's decisions precomputed and replayed straight into `hfo.HFOEnvironment`.

`python -m hfo_bridge.overhead --hfo-root PATH --library DIR --episodes 100` plays the
library's first policy through the bridge, records every HFO command it sent, replays them on
a fresh server, alternating the two `--rounds` times; prints and returns both rates.
"""

import argparse
import json
import multiprocessing
import os
import time
from pathlib import Path

from hfo_bridge import agents, launcher, validate
from hfo_bridge.env import HFOEnv
from hfo_bridge.link import redirect_output


def _bridge(conn, root, library_dir, episodes, log_dir):
    """Child: play `episodes` through the bridge; send (cycles, seconds, HFO commands)."""
    redirect_output(Path(log_dir) / "overhead-bridge.log")
    library, _ = validate.load_library(library_dir)
    agent = agents.PolicyAgent(library.policy(0))
    commands, cycles, seconds = [], 0, 0.0
    with launcher.Server(root, "base", log_dir=log_dir, note=True) as server:
        env = HFOEnv.connect(server, in_process=True)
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
        env.close()
    conn.send((cycles, seconds, commands))


def _replay(conn, root, commands, log_dir):
    """Child: connect raw HFO and send the precomputed commands, one per cycle, timed."""
    redirect_output(Path(log_dir) / "overhead-replay.log")
    with launcher.Server(root, "base", log_dir=log_dir, note=True) as server:
        _replay_into(conn, server, commands)


def _replay_into(conn, server, commands):
    """The timed replay: raw act, getState and step, one command per cycle."""
    hfo = launcher.load_hfo_module(server.root)
    env = hfo.HFOEnvironment()
    env.connectToServer(
        hfo.HIGH_LEVEL_FEATURE_SET,
        server.config_dir,
        server.port,
        "localhost",
        server.team_name,
        False,
    )
    start = time.perf_counter()
    for command, params in commands:
        env.act(command, *params)
        env.getState()
        env.step()
    conn.send(time.perf_counter() - start)
    env.act(hfo.QUIT)
    env.step()


def _in_child(target, *args):
    """Run `target(conn, *args)` in a fresh process (HFO's client connects once per
    process) and return what it sends; its server is reaped if it died without stopping it."""
    context = multiprocessing.get_context("spawn")
    parent, child = context.Pipe()
    process = context.Process(target=target, args=(child, *args))
    process.start()
    child.close()
    try:
        return parent.recv()
    finally:
        process.join(timeout=30)
        if process.is_alive():
            process.kill()
        for note in Path(args[-1]).glob("server-*.json"):
            launcher.reap(note.parent, int(note.stem.split("-")[1]))


def measure(hfo_root, library_dir, episodes, rounds, log_dir):
    """Cycles per second through the bridge and replayed, for each round; the overhead."""
    root = launcher.check_root(hfo_root)
    validate.load_library(library_dir)
    Path(log_dir).mkdir(parents=True, exist_ok=True)
    results = []
    for _ in range(rounds):
        cycles, bridge_seconds, commands = _in_child(
            _bridge, root, str(library_dir), episodes, str(log_dir)
        )
        replay_seconds = _in_child(_replay, root, commands, str(log_dir))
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
