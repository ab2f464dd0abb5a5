"""What the surrogate answers to: real-HFO measurements of fixed policies, as one data file.

`data/hfo_reference.json` (written by `otlpp calibrate`) holds, for each real teammate and fixed
policy of `calibration.POLICIES`: outcome fractions with Wilson intervals, episode lengths, and
what the team model sees (`surrogate.team_view`). `measure` plays the same policies in the
surrogate with each teammate's counterpart style (`COUNTERPARTS`); `compare` says, cell by cell,
whether each figure lies within its target (`OUTCOME_TOLERANCE`, `LENGTH_TOLERANCE`).
"""

import json
from collections import Counter
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import surrogate
from surrogate import calibration, defense_view, team_view
from surrogate.env import HalfField2v2

REFERENCE_PATH = Path(__file__).parent / "data" / "hfo_reference.json"
POLICIES_PATH = Path(__file__).parent / "data" / "hfo_policies.json"  # otlpp policy-fidelity
# The surrogate style that stands for each teammate real HFO has offline.
COUNTERPARTS = {"base": "agent2d", "helios": "helios"}
OUTCOME_TOLERANCE = 0.05  # each outcome fraction within this of real HFO...
LENGTH_TOLERANCE = 0.15  # ...and the mean episode length within this fraction
POLICY_TOLERANCE = 0.10  # a learned policy's real goal fraction within this of its surrogate one
IDENTIFICATION_TARGET = 0.90  # share of PLASTIC-Policy runs that pick the counterpart entry
OUTCOMES = tuple(calibration.OUTCOMES)
EPISODES_PER_ENV = 8  # episodes each surrogate env plays in a row (less waiting on the slowest)
ENV = HalfField2v2()


def load_reference(path=REFERENCE_PATH):
    """The real-HFO reference data file; ValueError naming the file when missing or malformed."""
    path = Path(path)
    try:
        reference = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as error:
        raise ValueError(
            f"cannot read the real-HFO reference {path}: {error}; write one with `otlpp "
            "calibrate --out DIR --write-reference PATH`"
        ) from error
    for key in ("meta", "cells"):
        if key not in reference:
            raise ValueError(f"{path} is not a real-HFO reference file: no {key!r}")
    for teammate, policy, cell in cells(reference):
        if len(cell.get("team_view", ())) != team_view.NUM_TERMS:
            raise ValueError(
                f"{path}: cell {teammate}/{policy} has {len(cell.get('team_view', ()))} "
                f"team-view sums, this version records {team_view.NUM_TERMS}; measure the "
                "reference again with `otlpp calibrate`"
            )
        if len(cell.get("defense_view", [0.0] * defense_view.NUM_TERMS)) != defense_view.NUM_TERMS:
            raise ValueError(
                f"{path}: cell {teammate}/{policy} has {len(cell['defense_view'])} "
                f"defence-view sums, this version records {defense_view.NUM_TERMS}; measure "
                "the reference again with `otlpp calibrate`"
            )
    return reference


def cells(reference, held_out=None):
    """(teammate, policy, cell) for every cell of `reference`; `held_out` True/False keeps
    only the cells held out of the fit / used by it, None all."""
    for teammate, policies in reference["cells"].items():
        for policy, cell in policies.items():
            if held_out is None or cell.get("held_out", False) == held_out:
                yield teammate, policy, cell


def compare(real, measured):
    """Per outcome and for the episode length: (real, surrogate, within target) of a cell."""
    rows = {}
    for outcome in OUTCOMES:
        difference = abs(measured[outcome] - real[outcome])
        rows[outcome] = (real[outcome], measured[outcome], difference <= OUTCOME_TOLERANCE)
    ratio = measured["cycles"] / real["cycles"]
    rows["cycles"] = (real["cycles"], measured["cycles"], abs(ratio - 1.0) <= LENGTH_TOLERANCE)
    return rows


def measure_params(params_by_cell, episodes, key):
    """Rows (`calibration.summarize`) of `episodes` episodes for each cell and each params
    candidate: `params_by_cell` maps (teammate, policy) to EnvParams with a leading candidate
    axis; returns {(teammate, policy): [row per candidate]}. One call per policy (cells x
    candidates x envs, each env playing EPISODES_PER_ENV episodes) of one compiled program
    (`calibration.policy_by_index`: compiling one program a policy cost 8x), every candidate
    on the same episodes (common random numbers)."""
    envs = -(-episodes // EPISODES_PER_ENV)
    by_policy = {}
    for (teammate, policy), params in params_by_cell.items():
        by_policy.setdefault(policy, []).append((teammate, params))
    rows = {}
    for policy, cells_ in by_policy.items():
        count = jax.tree.leaves(cells_[0][1])[0].shape[0]
        params = jax.tree.map(
            lambda *xs: jnp.repeat(jnp.concatenate(xs), envs, axis=0), *(p for _, p in cells_)
        )
        totals = calibration.play(
            jax.random.fold_in(key, list(calibration.POLICIES).index(policy)),
            ENV,
            params,
            calibration.policy_by_index,
            jnp.tile(jnp.arange(envs), count * len(cells_)),
            EPISODES_PER_ENV,
            policy_params=jnp.int32(list(calibration.POLICIES).index(policy)),
        )
        # env order: cell, candidate, env
        totals = {
            name: np.asarray(x).reshape(len(cells_), count, envs, *x.shape[1:]).sum(axis=2)
            for name, x in totals.items()
        }
        for i, (teammate, _) in enumerate(cells_):
            rows[(teammate, policy)] = [
                calibration.summarize({name: x[i, c] for name, x in totals.items()})
                for c in range(count)
            ]
    return rows


def measure(reference, episodes=2000, seed=0, held_out=None):
    """The surrogate's row for every cell of `reference` (or its fitted / held-out ones),
    each teammate played by its counterpart style: {(teammate, policy): row}."""
    params = {
        (teammate, policy): calibration.broadcast(surrogate.make(COUNTERPARTS[teammate])[1], 1)
        for teammate, policy, _ in cells(reference, held_out)
    }
    rows = measure_params(params, episodes, jax.random.key(seed))
    return {cell: per_candidate[0] for cell, per_candidate in rows.items()}


def report(reference, sources):
    """Markdown: each cell's real outcome fractions and length, then each of `sources`
    ({label: {(teammate, policy): row}}) with a check mark where a figure meets its target."""
    lines = [
        "| teammate | policy | source | " + " | ".join(OUTCOMES) + " | cycles |",
        "|---" * (len(OUTCOMES) + 4) + "|",
    ]
    for teammate, policy, cell in cells(reference):
        name = f"{policy} (held out)" if cell.get("held_out") else policy
        lo_hi = [
            f"{cell[o]:.2f} ({cell['ci95'][o][0]:.2f}-{cell['ci95'][o][1]:.2f})" for o in OUTCOMES
        ]
        lines.append(
            f"| {teammate} | {name} | real HFO, {cell['episodes']} episodes | "
            + " | ".join(lo_hi)
            + f" | {cell['cycles']:.0f} |"
        )
        for label, rows in sources.items():
            row = rows[(teammate, policy)]
            checks = compare(cell, row)
            marks = [f"{row[o]:.2f}" + (" ✓" if checks[o][2] else " ✗") for o in OUTCOMES]
            length = f"{row['cycles']:.0f}" + (" ✓" if checks["cycles"][2] else " ✗")
            lines.append(f"| | | {label} | " + " | ".join(marks) + f" | {length} |")
    return "\n".join(lines) + "\n"


def pooled_views(reference, sources, view):
    """(teammate, label, sums): each teammate's `view` sums ("team_view" or "defense_view")
    pooled over its cells, in real HFO and in each of `sources` ({label: {(teammate, policy):
    row}})."""
    by_teammate = {}
    for teammate, policy, _cell in cells(reference):
        by_teammate.setdefault(teammate, []).append(policy)
    for teammate, policies in by_teammate.items():
        views = {"real HFO": [reference["cells"][teammate][p][view] for p in policies]}
        views |= {
            label: [rows[(teammate, p)][view] for p in policies] for label, rows in sources.items()
        }
        for label, sums in views.items():
            yield teammate, label, np.sum([np.asarray(s, np.float64) for s in sums], axis=0)


def formation_report(reference, sources):
    """Markdown: where each teammate waits (`team_view.formation`, pooled over its cells), in
    real HFO and in each of `sources` ({label: {(teammate, policy): row}})."""
    inputs = team_view.BALL_FORMATION_INPUTS
    header = [f"x: {i}" for i in inputs] + ["x: sd"] + [f"y: {i}" for i in inputs] + ["y: sd"]
    lines = [
        "| teammate | source | " + " | ".join(header) + " |",
        "|---" * (len(header) + 2) + "|",
    ]
    for teammate, label, sums in pooled_views(reference, sources, "team_view"):
        coefficients, sd, _ = team_view.formation(sums, inputs)
        numbers = [*coefficients[0], sd[0], *coefficients[1], sd[1]]
        lines.append(f"| {teammate} | {label} | " + " | ".join(f"{v:.2f}" for v in numbers) + " |")
    return "\n".join(lines) + "\n"


def context_report(reference, sources):
    """Markdown: how often each teammate is in each of the team view's contexts
    (`team_view.CONTEXTS`, pooled over its cells) and its mean speed there (metres a step),
    in real HFO and in each of `sources` ({label: {(teammate, policy): row}})."""
    lines = [
        "| teammate | source | " + " | ".join(team_view.CONTEXTS) + " |",
        "|---" * (len(team_view.CONTEXTS) + 2) + "|",
    ]
    for teammate, label, sums in pooled_views(reference, sources, "team_view"):
        contexts = team_view.summarize(sums)["contexts"]
        shares = [
            f"{contexts[c]['share']:.2f} ({contexts[c]['speed']['mean']:.2f})"
            for c in team_view.CONTEXTS
        ]
        lines.append(f"| {teammate} | {label} | " + " | ".join(shares) + " |")
    return "\n".join(lines) + "\n"


def defense_report(reference, sources):
    """Markdown: where the goalie and the defender stand (`defense_view.formation`, pooled
    over each teammate's cells) with the ball at `defense_view.READ_AT`, in real HFO and in
    each of `sources`; a line saying so where the reference has no defence view."""
    if not all("defense_view" in cell for *_, cell in cells(reference)):
        return (
            "The reference file has no defence view: `otlpp calibrate` records it since "
            "2026-12-18.\n"
        )
    header = [
        f"{p} at ball ({x:.0f}, {y:.0f})"
        for p in defense_view.PLAYERS
        for x, y in defense_view.READ_AT
    ]
    lines = ["| teammate | source | " + " | ".join(header) + " |", "|---" * (len(header) + 2) + "|"]
    at = np.column_stack([np.ones(len(defense_view.READ_AT)), defense_view.READ_AT])
    for teammate, label, sums in pooled_views(reference, sources, "defense_view"):
        fits, _ = defense_view.formation(sums)
        stands = [at @ fits[player][0].T for player in defense_view.PLAYERS]
        cells_ = [f"({x:.1f}, {y:.1f})" for player in stands for x, y in player]
        lines.append(f"| {teammate} | {label} | " + " | ".join(cells_) + " |")
    return "\n".join(lines) + "\n"


ZONE_OUTCOMES = ("captured", "out_of_bounds")  # where goals and time-outs end says little


def zone_labels():
    """Column names of `calibration.END_ZONE_EDGES`' zones: x < 30, 30-40, 40-47, x >= 47."""
    edges = calibration.END_ZONE_EDGES
    inner = [f"{lo:.0f}-{hi:.0f}" for lo, hi in zip(edges, edges[1:], strict=False)]
    return [f"x < {edges[0]:.0f}", *inner, f"x >= {edges[-1]:.0f}"]


def end_zone_report(reference, sources):
    """Markdown: the share of episodes captured or out of bounds with the ball in each end
    zone, in real HFO and in each of `sources` ({label: {(teammate, policy): row}}), marked
    where within the outcome tolerance; a line saying so where the reference has no end
    zones."""
    if not all("end_zones" in cell for *_, cell in cells(reference)):
        return (
            "The reference file has no end zones: `otlpp calibrate` records them since "
            "2026-12-25.\n"
        )
    header = [f"{o}: {z}" for o in ZONE_OUTCOMES for z in zone_labels()]
    lines = [
        "| teammate | policy | source | " + " | ".join(header) + " |",
        "|---" * (len(header) + 3) + "|",
    ]
    for teammate, policy, cell in cells(reference):
        real = [share for o in ZONE_OUTCOMES for share in cell["end_zones"][o]]
        lines.append(
            f"| {teammate} | {policy} | real HFO | " + " | ".join(f"{v:.2f}" for v in real) + " |"
        )
        for label, rows in sources.items():
            row = rows[(teammate, policy)]
            zones = calibration.end_zone_shares(row["end_zones"], row["episodes"])
            shares = [share for o in ZONE_OUTCOMES for share in zones[o]]
            marks = [
                f"{v:.2f}" + (" ✓" if abs(v - r) <= OUTCOME_TOLERANCE else " ✗")
                for v, r in zip(shares, real, strict=True)
            ]
            lines.append(f"| | | {label} | " + " | ".join(marks) + " |")
    return "\n".join(lines) + "\n"


def _fraction(cell, outcome="goal"):
    low, high = cell["ci95"][outcome]
    return f"{cell[outcome]:.2f} ({low:.2f}-{high:.2f})"


def library_lines(run):
    """The page's line on how the measured library was learned (`library_run` in the
    data file), none where it was not recorded."""
    if not run:
        return []
    size = run["team_model_size"]
    return [
        "",
        f"The library: the library stage of `otlpp reproduce --preset {run['preset']}` (seed "
        f"{run['seed']}), {run['library_timesteps']:,} steps an entry, a DQN of hidden sizes "
        f"{tuple(run['hidden_sizes'])}, team models of "
        + (f"{size:,} pairs." if size else "every recorded pair."),
    ]


def policy_report(data):
    """Markdown of a learned-policy fidelity data file (`otlpp policy-fidelity`): each entry's
    goal fraction in both simulators, what it did and where its episodes ended, and which
    entry PLASTIC-Policy picked with each real teammate."""
    lines = [
        "| library entry | real teammate | surrogate goal | real HFO goal | difference | "
        "within 0.10 | real captured | episodes (surrogate / real) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in data["policies"]:
        real, sim = row["real"], row["surrogate"]
        difference = real["goal"] - sim["goal"]
        ok = "✓" if abs(difference) <= POLICY_TOLERANCE else "✗"
        lines.append(
            f"| {row['entry']} | {row['teammate']} | {_fraction(sim)} | {_fraction(real)} | "
            f"{difference:+.2f} | {ok} | {real['captured']:.2f} | "
            f"{sim['episodes']} / {real['episodes']} |"
        )
    names = list(data["policies"][0]["real"]["actions"]) if data["policies"] else []
    lines += ["", "Actions chosen (share of steps), surrogate / real HFO:", ""]
    lines += [
        "| entry | teammate | " + " | ".join(names) + " |",
        "|---|---|" + "---|" * len(names),
    ]
    for row in data["policies"]:
        shares = [
            f"{row['surrogate']['actions'][a]:.2f} / {row['real']['actions'][a]:.2f}" for a in names
        ]
        lines.append(f"| {row['entry']} | {row['teammate']} | " + " | ".join(shares) + " |")
    edges = data["meta"]["end_zone_edges"]
    zones = [f"x < {edges[0]:g}"]
    zones += [f"{lo:g}-{hi:g}" for lo, hi in zip(edges[:-1], edges[1:], strict=True)]
    zones += [f"x > {edges[-1]:g}"]
    lines += [
        "",
        "Where episodes ended: share of episodes by outcome and the ball's x (metres), "
        "surrogate / real HFO:",
        "",
        "| entry | teammate | outcome | " + " | ".join(zones) + " |",
        "|---|---|---|" + "---|" * len(zones),
    ]
    for row in data["policies"]:
        for outcome in OUTCOMES:
            sim, real = row["surrogate"]["end_zones"][outcome], row["real"]["end_zones"][outcome]
            cells_ = " | ".join(f"{a:.2f} / {b:.2f}" for a, b in zip(sim, real, strict=True))
            lines.append(f"| {row['entry']} | {row['teammate']} | {outcome} | {cells_} |")
    lines += [
        "",
        "| real teammate | PLASTIC-Policy runs | games a run | picked the counterpart | target |",
        "|---|---|---|---|---|",
    ]
    for teammate, result in data["identification"].items():
        picks = ", ".join(f"{name} {n}" for name, n in sorted(Counter(result["picks"]).items()))
        lines.append(
            f"| {teammate} | {len(result['picks'])} ({picks}) | {result['games']} | "
            f"{result['correct']:.0%} ({result['counterpart']}) | {IDENTIFICATION_TARGET:.0%} |"
        )
    return "\n".join(lines) + "\n"


def fit_steps(fit_meta):
    """The fit's coordinate scan (if any) and search, in words, for the page."""
    search = fit_meta["search"]
    steps = (
        f"a search by {search['method']}, {search['generations']} generations of "
        f"{search['population']} candidates"
        if search["generations"]
        else "no search"
    )
    scan = fit_meta.get("scan", {}).get("history", [])
    if not scan:
        return steps
    fields = ", ".join(f"{h['field']} (to {h['value']:.2f})" for h in scan)
    return f"a coordinate scan of {fields}, {fit_meta['scan']['points']} values each, then {steps}"


def page(reference, fit, policies=None, current=None, identified=()):
    """The docs page on the surrogate's fidelity from the data files: the reference cells
    beside `current` (`measure`'s rows of the surrogate as it is) and the fit's own check rows
    before and after, what was fitted, the offline identification of the real teammates
    (`identified`, `identification.section`'s lines) and the learned-policy fidelity and
    identification (`policy_report`) when measured."""
    meta, fit_meta = reference["meta"], fit["meta"]
    check = {tuple(name.split("/")): rows for name, rows in fit["check"].items()}
    episodes = fit_meta["loss"]["check_episodes_per_cell"]
    now = {} if current is None else {"surrogate now": current}
    sources = now | {
        f"at the fit ({fit_meta['date']}): designed": {
            cell: rows["designed"] for cell, rows in check.items()
        },
        "surrogate fitted" if fit["accepted"] else "fit's candidate (rejected)": {
            cell: rows["fitted"] for cell, rows in check.items()
        },
    }
    values = "; ".join(
        f"{group}: " + ", ".join(f"{k} {v:.2f}" for k, v in fields.items())
        for group, fields in fit["candidate"].items()
    )
    designed, fitted_ = (fit_meta["check_summary"][s] for s in ("designed", "fitted"))
    verdict = (
        "Accepted: the surrogate plays these values."
        if fit["accepted"]
        else "Rejected: on the fresh check, against the designed values or the shipped fit, "
        "the candidate raised the loss, met the targets in fewer cells or raised the held-out "
        "cells' loss by more than one standard error over the check's seeds."
    ) + (
        f" Cells meeting every target: {designed['cells_met']} designed, "
        f"{fitted_['cells_met']} fitted; held-out cells' loss {designed['held_out_loss']:.1f} "
        f"designed, {fitted_['held_out_loss']:.1f} fitted."
    )
    change = fit_meta["check_summary"].get("held_out_change")
    if change:
        verdict += (
            f" Its change over {change['seeds']} check seeds: {change['mean']:+.1f} "
            f"(standard error {change['standard_error']:.1f})."
        )
    shipped = fit_meta["check_summary"].get("shipped")
    if shipped:
        from_shipped = fit_meta["check_summary"]["held_out_change_from_shipped"]
        verdict += (
            f" The fit shipped before it, on the same check: loss {fit_meta['loss']['shipped']:.2f}"
            f" over the fitted cells, {shipped['cells_met']} cells meeting every target, "
            f"held-out cells' loss {shipped['held_out_loss']:.1f} (the candidate's change from "
            f"it {from_shipped['mean']:+.1f}, standard error {from_shipped['standard_error']:.1f})."
        )
    lines = [
        "# The surrogate and its fidelity to real HFO",
        "",
        "Generated by `otlpp fidelity --page docs/fidelity.md` from `surrogate/data/`; do not "
        "edit by hand.",
        "",
        "## Real HFO's reference cells",
        "",
        f"`{meta['command']}` (HFO {meta['hfo_commit'][:10]}, {meta['date']}; {meta['setting']}).",
        f"Targets: each outcome within {OUTCOME_TOLERANCE} of real HFO (✓), the mean episode "
        f"length within {LENGTH_TOLERANCE:.0%}. Held-out policies were not fitted to. Real "
        "fractions with their 95% Wilson intervals; the surrogate's rows over "
        f"{episodes} episodes a cell (the fit's) or as `otlpp fidelity --page` measured them.",
        "",
        report(reference, sources),
        "",
        "## Where play is lost",
        "",
        "Share of episodes that end captured or out of bounds with the ball (its last in-trial "
        "position) in each zone of x, in metres from the halfway line (goal line 52.5): "
        "outcome fractions can match while the surrogate loses the ball in the wrong place. "
        f"Marked where within {OUTCOME_TOLERANCE} of real HFO; the fit's loss counts every "
        "outcome's zones (`fit.end_zone_residuals`).",
        "",
        end_zone_report(reference, now),
        "",
        "## Where the teammate waits",
        "",
        "The least-squares fit of the teammate's position (metres) on the ball's while it is "
        "at least 2 m from the ball (`team_view.formation`), pooled over every cell: what the "
        "team models see most of the time (the fit matches it over the fitted cells).",
        "",
        formation_report(reference, now),
        "",
        "## What the team model sees",
        "",
        "Share of in-trial steps in each context of `team_view` (the agent has the ball; else "
        f"the teammate within {team_view.CONTEXT_EDGES[0]:.0f} m of it, within "
        f"{team_view.CONTEXT_EDGES[1]:.0f} m, farther), pooled over every cell, with the "
        "teammate's mean speed there in metres a step: where the team models' recorded states "
        "lie.",
        "",
        context_report(reference, now),
        "",
        "## Where the defence stands",
        "",
        "The least-squares fit of the goalie's and the defender's positions (metres) on the "
        "ball's over every in-trial step (`defense_view.formation`), pooled over every cell, "
        "read with the ball at three places.",
        "",
        defense_report(reference, now),
        "",
        "## The fit",
        "",
        f"`{fit_meta['command']}` ({fit_meta['date']}): the formations by "
        f"{fit_meta['formation']['method']} ({fit_meta['formation']['iterations']} iterations "
        f"before and after the search), then {fit_steps(fit_meta)}, "
        f"{fit_meta['search']['episodes_per_cell']} episodes a cell; mean loss over "
        f"the fitted cells {fit_meta['loss']['designed']:.2f} as designed, "
        f"{fit_meta['loss']['fitted']:.2f} fitted.",
        "",
        f"Candidate: {values}.",
        "",
        verdict,
        "",
        "Free: " + "; ".join(f"{k}: {v}" for k, v in fit_meta["free"].items()) + ".",
        "",
        *identified,
    ]
    if policies is not None:
        lines += [
            "## Learned policies and identification in real HFO",
            "",
            f"`{policies['meta']['command']}` ({policies['meta']['date']}).",
            *library_lines(policies["meta"].get("library_run")),
            "",
            policy_report(policies),
        ]
    return "\n".join(lines)
