"""The bridge's overhead in server cycles per second, three ways, each on a fresh server:
`live`, the library's first policy deciding through the bridge (HFO's client in-process, as
validation workers run fixed policies); `bridge_precomputed`, the same task actions replayed
through the bridge (no policy); `raw_precomputed`, the same HFO commands sent straight into
`hfo.HFOEnvironment` (no bridge, no policy).

`python -m hfo_bridge.overhead --hfo-root PATH --library DIR --episodes 60 --rounds 4`
prints and returns the rates, both overheads (bridge alone, bridge plus policy) and the live
policy's own time per decision in the running game (features and forward pass, timed around
`act`), which tells the policy's share from the noise of a loaded machine.
"""

import argparse
import json
import multiprocessing
import os
import statistics
import time
from pathlib import Path

from hfo_bridge import agents, launcher, validate
from hfo_bridge.env import HFOEnv
from hfo_bridge.link import QUIT, redirect_output


def _bridge(conn, root, library_dir, episodes, log_dir, actions=None):
    """Child: play through the bridge, `episodes` trials of the library's first policy or
    the precomputed task `actions`; send (cycles, seconds, HFO commands, task actions,
    seconds spent deciding)."""
    redirect_output(Path(log_dir) / "overhead-bridge.log")
    library, _ = validate.load_library(library_dir)
    policy = agents.PolicyAgent(library.policy(0))
    commands, taken, cycles, seconds, deciding = [], [], 0, 0.0, 0.0
    with launcher.Server(root, "base", log_dir=log_dir, note=True) as server:
        env = HFOEnv.connect(server, in_process=True)
        games, start = 0, time.perf_counter()
        while games < episodes if actions is None else len(taken) < len(actions):
            if actions is None:
                decision = time.perf_counter()
                action = policy.act(env.observe(), env.features)
                deciding += time.perf_counter() - decision
            else:
                action = actions[len(taken)]
            _, _, terminated, truncated, info = env.step(action)
            games += terminated or truncated
            taken.append(action)
            commands.extend([info["hfo_action"]] * info["cycles"])
            cycles += info["cycles"]
        seconds = time.perf_counter() - start
        env.close()
    conn.send((cycles, seconds, commands, taken, deciding))


def _replay(conn, root, commands, log_dir):
    """Child: connect raw HFO and send the precomputed commands, one per cycle, timed."""
    redirect_output(Path(log_dir) / "overhead-replay.log")
    with launcher.Server(root, "base", log_dir=log_dir, note=True) as server:
        _replay_into(conn, server, commands)


def _replay_into(conn, server, commands):
    """The timed replay: raw act, getState and step, one command per cycle."""
    env = launcher.connect_client(server)
    start = time.perf_counter()
    for command, params in commands:
        env.act(command, *params)
        env.getState()
        env.step()
    conn.send(time.perf_counter() - start)
    env.act(QUIT)
    env.step()


TRIES = 3  # a side whose server fails to start (a loaded machine) is run again


def _in_child(target, log_dir, *args):
    """Run `target(conn, *args)` in a fresh process (HFO's client connects once per
    process) and return what it sends, trying again if the child dies first; its server
    (noted in `log_dir`) is reaped if the child died without stopping it."""
    context = multiprocessing.get_context("spawn")
    for attempt in range(TRIES):
        parent, child = context.Pipe()
        process = context.Process(target=target, args=(child, *args))
        process.start()
        child.close()
        try:
            return parent.recv()
        except EOFError:
            if attempt == TRIES - 1:
                raise launcher.HFOError(
                    f"{target.__name__} failed {TRIES} times; see the logs in {log_dir}"
                ) from None
        finally:
            process.join(timeout=30)
            if process.is_alive():
                process.kill()
            for note in Path(log_dir).glob("server-*.json"):
                launcher.reap(note.parent, int(note.stem.split("-")[1]))


def _rate(way):
    return way["cycles"] / way["seconds"]


def measure(hfo_root, library_dir, episodes, rounds, log_dir):
    """Cycles per second of each way, per round and in total; the overheads vs raw HFO,
    pooled and as the median of the rounds' (the ways of a round run back to back, so a
    round's ratio drifts less with the machine's other load)."""
    root = launcher.check_root(hfo_root)
    validate.load_library(library_dir)
    Path(log_dir).mkdir(parents=True, exist_ok=True)
    rounds_out = []
    for _ in range(rounds):
        logs = str(log_dir)
        live = _in_child(_bridge, logs, root, str(library_dir), episodes, logs)
        bridge = _in_child(_bridge, logs, root, str(library_dir), episodes, logs, live[3])
        raw_seconds = _in_child(_replay, logs, root, live[2], logs)
        rounds_out.append(
            {
                "live": {
                    "cycles": live[0],
                    "seconds": live[1],
                    "decisions": len(live[3]),
                    "policy_seconds": live[4],
                },
                "bridge_precomputed": {"cycles": bridge[0], "seconds": bridge[1]},
                "raw_precomputed": {"cycles": live[0], "seconds": raw_seconds},
            }
        )
    totals = {
        name: sum(r[name]["cycles"] for r in rounds_out)
        / sum(r[name]["seconds"] for r in rounds_out)
        for name in ("live", "bridge_precomputed", "raw_precomputed")
    }
    raw = totals["raw_precomputed"]

    def round_overhead(way):
        return statistics.median(
            1.0 - _rate(r[way]) / _rate(r["raw_precomputed"]) for r in rounds_out
        )

    live = [r["live"] for r in rounds_out]
    policy_seconds = sum(r["policy_seconds"] for r in live)
    return {
        "rounds": rounds_out,
        "cycles_per_second": totals,
        "bridge_overhead": 1.0 - totals["bridge_precomputed"] / raw,
        "overhead_with_policy": 1.0 - totals["live"] / raw,
        "bridge_overhead_median_round": round_overhead("bridge_precomputed"),
        "overhead_with_policy_median_round": round_overhead("live"),
        "policy_us_per_decision": 1e6 * policy_seconds / sum(r["decisions"] for r in live),
        "policy_share_of_live": policy_seconds / sum(r["seconds"] for r in live),
    }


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
