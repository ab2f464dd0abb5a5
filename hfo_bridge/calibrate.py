"""Real-HFO references for the surrogate (`otlpp calibrate`): the fixed policies of
`surrogate.calibration` played with each real teammate, written as the data file that
`surrogate.fidelity` and the fit read.

Each (teammate, policy) cell is a validation run of its own under `OUT/<teammate>-<policy>/`
(one record per finished episode, servers replaced when they die, `--resume` continues), so a
long measurement survives interruptions; the reference file pools the records when every cell
is complete.
"""

import datetime
import json
import subprocess
from pathlib import Path

import numpy as np

from hfo_bridge import agents, launcher
from hfo_bridge.validate import (
    FIXED,
    RUN,
    RunError,
    open_run,
    read_results,
    run_episodes,
    run_workers,
    summarize,
    wilson_interval,
)
from otlpp_jax import task
from surrogate import calibration, defense_view, fidelity, team_view

OUTCOME_NAMES = {status.name: name for name, status in calibration.OUTCOMES.items()}


def play_hfo(hfo_root, policy, episodes, teammate="base", seed=0, out="."):
    """Episode records of a fixed `policy` in real HFO (the server replaced if it dies)."""
    spec = {
        "hfo_root": str(launcher.check_root(hfo_root)),
        "teammate": teammate,
        "seed": seed,
        "out": str(out),
    }
    records = []
    agent = agents.RecordingAgent(agents.FunctionAgent(policy, seed))
    run_episodes(spec, range(episodes), agent=agent, on_record=records.append)
    return records


def hfo_commit(root):
    """The git commit of the HFO install at `root`, or "unknown" outside a git checkout."""
    try:
        result = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
        )
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return result.stdout.strip()


def cell_spec(root, teammate, policy, episodes, seed, out, transitions=False, game_logs=False):
    """The validation-run spec of one (teammate, policy) cell; with `transitions` its records
    keep every in-trial (s, s'); with `game_logs` its servers write HFO's logs
    (`hfo_bridge.game_log`)."""
    return {
        "hfo_root": str(root),
        "teammate": teammate,
        "method": FIXED,
        "policy": policy,
        "episodes": episodes,
        "seed": seed,
        "out": str((Path(out) / f"{teammate}-{policy}").resolve()),
        **({"transitions": True} if transitions else {}),
        **({"game_logs": True} if game_logs else {}),
    }


def end_zone_counts(records):
    """Per outcome, how many episode records ended with the ball (`end_ball`, its last
    in-trial position) in each of `calibration.END_ZONE_EDGES`' zones: where play was lost,
    which outcome fractions alone do not show (`calibration.play`'s `end_zones`)."""
    zones = {name: [0] * (len(calibration.END_ZONE_EDGES) + 1) for name in OUTCOME_NAMES.values()}
    for record in records:
        zone = int(np.searchsorted(calibration.END_ZONE_EDGES, record["end_ball"][0]))
        zones[OUTCOME_NAMES[record["status"]]][zone] += 1
    return zones


def reference_cell(records, policy):
    """One cell of the reference file from its episode records."""
    summary = summarize(records)
    counts = {name: 0 for name in OUTCOME_NAMES.values()}
    for record in records:
        counts[OUTCOME_NAMES[record["status"]]] += 1
    n = len(records)
    cycles = np.array([r["cycles"] for r in records], np.float64)
    # Records from before 2026-12-18 have no defence view: the cell then has none.
    defence = (
        {"defense_view": np.sum([r["defense_view"] for r in records], 0).round(3).tolist()}
        if all("defense_view" in r for r in records)
        else {}
    )
    return {
        "episodes": n,
        **{name: count / n for name, count in counts.items()},
        "ci95": {name: list(wilson_interval(count, n)) for name, count in counts.items()},
        "cycles": float(cycles.mean()),
        "cycles_sd": float(cycles.std(ddof=1)) if n > 1 else 0.0,
        "steps": summary["steps_per_episode"],
        "actions": np.sum([r["actions"] for r in records], axis=0).tolist(),
        "team_view": np.sum([r["team_view"] for r in records], axis=0).round(3).tolist(),
        "held_out": policy in calibration.HELD_OUT_POLICIES,
        "end_zones": calibration.end_zone_shares(end_zone_counts(records), n),
        **defence,
    }


def transitions_arrays(cells):
    """The real (s, s') of each cell's episode records ({(teammate, policy): records}), as
    `surrogate.identification` reads them: per cell `TEAMMATE/POLICY/states`, `.../next_states`
    (float16, 12 features) and `.../episodes` (each pair's episode, in play order)."""
    arrays = {}
    for (teammate, policy), records in cells.items():
        name = f"{teammate}/{policy}"
        pairs = [r["transitions"] for r in records]
        for field in ("states", "next_states"):
            rows = [np.asarray(p[field], np.float16).reshape(-1, task.NUM_FEATURES) for p in pairs]
            arrays[f"{name}/{field}"] = np.concatenate(rows)
        arrays[f"{name}/episodes"] = np.concatenate(
            [np.full(len(p["states"]), i, np.int32) for i, p in enumerate(pairs)]
        )
    return arrays


def check_args(args):
    """The cells' (teammates, policies), the counts and the HFO install, checked before any
    server starts; returns the install's root."""
    args.policies = args.policies or list(calibration.POLICIES)
    for policy in args.policies:
        calibration.check_policy(policy)
    for teammate in args.teammates:
        launcher.check_teammate(teammate)
    if args.episodes <= 0:
        raise RunError(f"--episodes must be positive, got {args.episodes}")
    if args.workers < 1:
        raise RunError(f"--workers must be >= 1, got {args.workers}")
    if args.write_transitions and not args.transitions:
        raise RunError("--write-transitions needs --transitions (records without the pairs)")
    root = launcher.check_root(args.hfo_root)
    for teammate in args.teammates:
        launcher.check_teammate(teammate, root)
    launcher.load_hfo_module(root)
    return root


def open_cells(specs, resume):
    """Each cell's episode indices still to play. With `resume` the cells already in OUT
    continue and the others (a policy or teammate added since) start; a resume over an OUT
    that holds no cell at all is refused (a mistyped --out)."""
    there = [(Path(spec["out"]) / RUN).exists() for spec in specs]
    if resume and not any(there):
        out = Path(specs[0]["out"]).parent
        raise RunError(f"--resume: no calibration run to continue in {out}")
    return [open_run(spec, resume and found) for spec, found in zip(specs, there, strict=True)]


def calibrate(args):
    """`otlpp calibrate`: play every missing episode of every cell, then write the reference
    file (`OUT/hfo_reference.json`, and `--write-reference PATH` if given)."""
    root = check_args(args)
    out = Path(args.out)
    specs = [
        cell_spec(
            root, teammate, policy, args.episodes, args.seed, out, args.transitions, args.game_logs
        )
        for teammate in args.teammates
        for policy in args.policies
    ]
    remaining = open_cells(specs, args.resume)  # all refused before any plays
    for spec, todo in zip(specs, remaining, strict=True):
        if todo:
            print(f"{spec['teammate']} x {spec['policy']}: {len(todo)} episodes", flush=True)
            run_workers(spec, todo, args.workers)
    reference = {
        "meta": {
            "command": args.command_line,
            "hfo_commit": args.hfo_commit or hfo_commit(root),
            "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d"),
            "setting": "bin/HFO --fullstate, 1 agent + 1 NPC offense, base goalie + defender, "
            "--untouched-time 100, --frames-per-trial 1000",
            "team_view": {
                "contexts": team_view.CONTEXTS,
                "moves": team_view.MOVES,
                "formation_inputs": team_view.FORMATION_INPUTS,
            },
            "defense_view": {"variables": defense_view.VARIABLES},
        },
        "cells": {},
    }
    records = {
        (spec["teammate"], spec["policy"]): [
            r for i, r in sorted(read_results(spec["out"]).items()) if i < args.episodes
        ]
        for spec in specs
    }
    for (teammate, policy), cell_records in records.items():
        reference["cells"].setdefault(teammate, {})[policy] = reference_cell(cell_records, policy)
    text = json.dumps(reference, indent=1) + "\n"
    (out / "hfo_reference.json").write_text(text)
    if args.write_reference:
        Path(args.write_reference).write_text(text)
    if args.transitions:
        arrays = transitions_arrays(records)
        meta = np.array(json.dumps(reference["meta"]))
        for path in [out / "hfo_transitions.npz", *filter(None, [args.write_transitions])]:
            np.savez_compressed(path, meta=meta, **arrays)
    print(fidelity_table(reference))
    return reference


def fidelity_table(reference):
    """Markdown: the real outcome fractions and lengths of every cell."""
    outcomes = list(calibration.OUTCOMES)
    lines = [
        "| teammate | policy | episodes | " + " | ".join(outcomes) + " | cycles |",
        "|---" * (len(outcomes) + 4) + "|",
    ]
    for teammate, policy, cell in fidelity.cells(reference):
        values = " | ".join(f"{cell[o]:.3f}" for o in outcomes)
        lines.append(
            f"| {teammate} | {policy} | {cell['episodes']} | {values} | {cell['cycles']:.1f} |"
        )
    return "\n".join(lines)
