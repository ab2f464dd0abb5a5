"""Learned-policy fidelity (`otlpp policy-fidelity`): does a library learned on the surrogate
play in real HFO as it plays in the surrogate, and does PLASTIC-Policy over it identify the
real teammates?

For each library entry and real teammate: the entry played greedily in real HFO (a validation
run of its own under `OUT/policy-<entry>-<teammate>/`) and in the surrogate with the teammate's
counterpart style, each with its goal fraction (Wilson interval), outcomes, chosen actions and
where its episodes ended. Then `--identify-runs` PLASTIC-Policy runs of `--identify-games`
games with each real teammate, over the whole library (`OUT/identify-<teammate>-<i>/`), and
the entry each run settled on. Every run resumes (`--resume`); the data file
(`OUT/policy_fidelity.json`, and `--write-data PATH`) pools them when all are complete.
"""

import datetime
import json
import threading
from collections import Counter
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import surrogate
from hfo_bridge import launcher
from hfo_bridge.calibrate import OUTCOME_NAMES, end_zone_counts, hfo_commit
from hfo_bridge.validate import (
    RunError,
    load_library,
    open_run,
    read_results,
    run_workers,
    wilson_interval,
)
from otlpp_jax import dqn, task
from surrogate import calibration, fidelity

LIBRARY_RUN_FIELDS = ("preset", "seed", "library_timesteps", "team_model_size")


def library_run(library_path):
    """How the library was learned: LIBRARY_RUN_FIELDS and the DQN's hidden sizes from the
    config.json of the `otlpp reproduce` run it belongs to (beside it), or None for a library
    from elsewhere."""
    config_path = Path(library_path).resolve().parent / "config.json"
    if not config_path.is_file():
        return None
    config = json.loads(config_path.read_text())
    return {field: config.get(field) for field in LIBRARY_RUN_FIELDS} | {
        "hidden_sizes": config.get("dqn", {}).get("hidden_sizes")
    }


def greedy_policy(params, key, hfo_features):
    """A library entry's greedy action from the 24 HFO features (`calibration.play`'s form)."""
    return dqn.greedy(params, task.select_features(hfo_features))


def summary(outcome_counts, cycles, actions, end_zones):
    """A policy cell: outcome fractions with Wilson intervals, mean length, action shares and
    per outcome the share of episodes ending in each of `calibration.END_ZONE_EDGES`' zones."""
    n = int(sum(outcome_counts.values()))
    actions = np.asarray(actions, np.float64)
    return {
        "episodes": n,
        **{o: outcome_counts[o] / max(n, 1) for o in fidelity.OUTCOMES},
        "ci95": {o: list(wilson_interval(outcome_counts[o], n)) for o in fidelity.OUTCOMES},
        "cycles": float(cycles),
        "actions": {
            a.name: float(s)
            for a, s in zip(task.Action, actions / max(actions.sum(), 1), strict=True)
        },
        "end_zones": calibration.end_zone_shares(end_zones, n),
    }


def surrogate_cells(library, entries, teammates, episodes, seed):
    """{(entry, teammate): cell} of each entry played greedily in the surrogate with each
    teammate's counterpart style (teammates on one vmapped batch per entry)."""
    envs = -(-episodes // fidelity.EPISODES_PER_ENV)
    params = [
        calibration.broadcast(surrogate.make(fidelity.COUNTERPARTS[t])[1], envs) for t in teammates
    ]
    params = jax.tree.map(lambda *xs: jnp.concatenate(xs), *params)
    ids = jnp.tile(jnp.arange(envs), len(teammates))
    cells = {}
    for entry in entries:
        totals = calibration.play(
            jax.random.key(seed),
            fidelity.ENV,
            params,
            greedy_policy,
            ids,
            fidelity.EPISODES_PER_ENV,
            policy_params=library.policy(library.names.index(entry)),
        )
        totals = {
            k: np.asarray(v).reshape(len(teammates), envs, *v.shape[1:]).sum(axis=1)
            for k, v in totals.items()
        }
        for i, teammate in enumerate(teammates):
            counts = dict(zip(fidelity.OUTCOMES, totals["outcomes"][i].tolist(), strict=True))
            zones = dict(zip(fidelity.OUTCOMES, totals["end_zones"][i].tolist(), strict=True))
            cycles = totals["cycles"][i] / max(sum(counts.values()), 1)
            cells[(entry, teammate)] = summary(counts, cycles, totals["actions"][i], zones)
    return cells


def real_cell(records):
    """A policy cell from real episode records (`agents.RecordingAgent`'s)."""
    counts = Counter(OUTCOME_NAMES[r["status"]] for r in records)
    return summary(
        {o: counts.get(o, 0) for o in fidelity.OUTCOMES},
        np.mean([r["cycles"] for r in records]),
        np.sum([r["actions"] for r in records], axis=0),
        end_zone_counts(records),
    )


def run_spec(root, library_path, method, teammate, episodes, seed, out, policy=None, games=25):
    """A validation-run spec (`hfo_bridge.validate`) of one cell or identification run."""
    return {
        "hfo_root": str(root),
        "teammate": teammate,
        "library": str(Path(library_path).resolve()),
        "method": method,
        "policy": policy,
        "episodes": episodes,
        "seed": seed,
        "identify_games": games,
        "out": str(Path(out).resolve()),
    }


def check_args(args):
    """Everything checked before any server starts: (root, library, entries)."""
    for teammate in args.teammates:
        launcher.check_teammate(teammate)  # every teammate HFO has offline has a counterpart
    for name in ("episodes", "workers", "identify_games"):
        if getattr(args, name) < 1:
            raise RunError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if args.identify_runs < 0:
        raise RunError(f"--identify-runs must be >= 0, got {args.identify_runs}")
    library, _ = load_library(args.library)
    entries = args.entries or [fidelity.COUNTERPARTS[t] for t in args.teammates]
    unknown = [e for e in entries if e not in library.names]
    if unknown:
        raise RunError(f"--entries {unknown} are not in the library; valid: {list(library.names)}")
    root = launcher.check_root(args.hfo_root)
    for teammate in args.teammates:
        launcher.check_teammate(teammate, root)
    launcher.load_hfo_module(root)
    return root, library, entries


def run(args):
    """`otlpp policy-fidelity`: play what is missing, then write and print the data file."""
    root, library, entries = check_args(args)
    out = Path(args.out)
    cells = {
        (entry, teammate): run_spec(
            root,
            args.library,
            "policy",
            teammate,
            args.episodes,
            args.seed,
            out / f"policy-{entry}-{teammate}",
            policy=entry,
        )
        for entry in entries
        for teammate in args.teammates
    }
    identify = {
        (teammate, i): run_spec(
            root,
            args.library,
            "plastic",
            teammate,
            args.identify_games,
            args.seed + i,
            out / f"identify-{teammate}-{i}",
        )
        for teammate in args.teammates
        for i in range(args.identify_runs)
    }
    todo = {key: open_run(spec, args.resume) for key, spec in {**cells, **identify}.items()}
    for key, spec in cells.items():
        if todo[key]:
            print(f"{key[0]} entry with {key[1]}: {len(todo[key])} episodes", flush=True)
            run_workers(spec, todo[key], args.workers)
    pending = [(key, spec) for key, spec in identify.items() if todo[key]]
    for start in range(0, len(pending), args.workers):
        # PLASTIC's beliefs are one stream of games: one server a run, `workers` runs at once.
        threads = [
            threading.Thread(target=run_workers, args=(spec, todo[key], 1))
            for key, spec in pending[start : start + args.workers]
        ]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
    real = {key: real_cell(list(read_results(spec["out"]).values())) for key, spec in cells.items()}
    simulated = surrogate_cells(
        library, entries, args.teammates, args.surrogate_episodes, args.seed
    )
    picks = {}
    for (teammate, _), spec in identify.items():
        records = read_results(spec["out"])
        picks.setdefault(teammate, []).append(records[max(records)]["policy"])
    data = {
        "meta": {
            "command": args.command_line,
            "hfo_commit": args.hfo_commit or hfo_commit(root),
            "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d"),
            "library": str(Path(args.library).resolve()),
            "library_run": library_run(args.library),
            "library_entries": list(library.names),
            "counterparts": fidelity.COUNTERPARTS,
            "end_zone_edges": calibration.END_ZONE_EDGES,
        },
        "policies": [
            {
                "entry": entry,
                "teammate": teammate,
                "real": real[(entry, teammate)],
                "surrogate": simulated[(entry, teammate)],
            }
            for entry, teammate in cells
        ],
        "identification": {
            teammate: {
                "games": args.identify_games,
                "picks": runs,
                "counterpart": fidelity.COUNTERPARTS[teammate],
                "correct": sum(p == fidelity.COUNTERPARTS[teammate] for p in runs) / len(runs),
            }
            for teammate, runs in picks.items()
        },
    }
    text = json.dumps(data, indent=1) + "\n"
    (out / "policy_fidelity.json").write_text(text)
    if args.write_data:
        Path(args.write_data).write_text(text)
    print(fidelity.policy_report(data), end="")
    return data
