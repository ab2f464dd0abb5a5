"""The surrogate against the committed real-HFO reference (`surrogate/data/hfo_reference.json`,
written by `otlpp calibrate`): every cell, the held-out policies too, has each outcome fraction
within 0.05 of real HFO and its mean episode length within 15% (`surrogate.fidelity`)."""

import json
import re

import jax
import numpy as np
import pytest

from surrogate import (
    calibration,
    defense_view,
    fidelity,
    fit,
    fitted,
    identification,
    team_view,
)

REFERENCE = fidelity.load_reference()
EPISODES = 400  # surrogate episodes a cell: a standard error of at most 0.025 a fraction
# Cells the surrogate misses today (issue 13 open; docs/fidelity.md has the figures). Strict:
# a cell that starts meeting its targets fails here until it is taken off this list.
KNOWN_MISSES = {  # surrogate vs real
    ("base", "scripted"): "goal .54/.48, captured .34/.41",
    ("base", "random"): "goal .18/.25, oob .19/.14",
    ("base", "passer"): "captured .35/.41, oob .19/.11",
    ("base", "dribbler"): "goal .12/.06, oob .24/.36, 166 cycles/129",
    ("base", "long_dribbler"): "captured .57/.51, oob .38/.46",
    ("helios", "noop"): "92 cycles/78",
    ("helios", "random"): "oob .13/.08, 83 cycles/72",
    ("helios", "passer"): "goal .57/.66, captured .32/.26",
    ("helios", "chaser"): "captured .71/.66",
    ("helios", "shooter"): "goal .04/.10, captured .95/.86",
    ("helios", "dribbler"): "175 cycles/123",
    ("helios", "long_dribbler"): "goal .02/.08, captured .61/.48, oob .36/.44",
}


def known_miss(misses, key):
    """A strict xfail mark for a listed miss (it fails once the target is met), else none."""
    return [pytest.mark.xfail(strict=True, reason=misses[key])] if key in misses else []


CELLS = [
    pytest.param(
        teammate,
        policy,
        marks=known_miss(KNOWN_MISSES, (teammate, policy)),
        id=f"{teammate}-{policy}",
    )
    for teammate, policy, _ in fidelity.cells(REFERENCE)
]


@pytest.fixture(scope="module")
def measured():
    return fidelity.measure(REFERENCE, EPISODES, seed=0)


def test_reference_names_its_provenance_and_covers_the_cells():
    meta = REFERENCE["meta"]
    assert meta["command"].startswith("otlpp calibrate ")
    assert re.fullmatch(r"[0-9a-f]{40}", meta["hfo_commit"])
    assert re.fullmatch(r"\d{4}-\d{2}-\d{2}", meta["date"])
    assert set(REFERENCE["cells"]) == set(fidelity.COUNTERPARTS)
    for teammate, policies in REFERENCE["cells"].items():
        fitted = [p for p, c in policies.items() if not c["held_out"]]
        held_out = [p for p, c in policies.items() if c["held_out"]]
        assert len(fitted) >= 4 and held_out, teammate
        for policy, cell in policies.items():
            assert cell["episodes"] >= 1000, (teammate, policy)
            assert cell["held_out"] == (policy in calibration.HELD_OUT_POLICIES)
            fractions = [cell[o] for o in fidelity.OUTCOMES]
            assert np.isclose(sum(fractions), 1.0)
            for outcome in fidelity.OUTCOMES:
                low, high = cell["ci95"][outcome]
                assert low - 1e-12 <= cell[outcome] <= high + 1e-12
                zones = cell["end_zones"][outcome]
                assert len(zones) == len(calibration.END_ZONE_EDGES) + 1
                assert sum(zones) == pytest.approx(cell[outcome])


@pytest.mark.parametrize("teammate, policy", CELLS)
def test_surrogate_meets_the_targets(measured, teammate, policy):
    cell = REFERENCE["cells"][teammate][policy]
    checks = fidelity.compare(cell, measured[(teammate, policy)])
    missed = {k: f"real {r:.3f}, surrogate {s:.3f}" for k, (r, s, ok) in checks.items() if not ok}
    assert not missed, f"{teammate} x {policy}: {missed}"


# The committed fit's formations predate the 2026-12-22 reference, the agent's dribbles as
# agent2d's (DRIBBLE_TO's dodge and kick search, DRIBBLE's ShortDribbleGenerator) and the
# goalie's target as agent2d's (getTargetPoint), and the teammate's positioning dashes as
# agent2d's (styles.hold_power, Body_GoToPoint's dist_thr).
FORMATION_MISSES = {  # surrogate/real
    "base": "support_drift -.21/-.15",
    "helios": "support_drift -.30/-.25",
}


@pytest.mark.parametrize(
    "teammate",
    [pytest.param(t, marks=known_miss(FORMATION_MISSES, t)) for t in sorted(fidelity.COUNTERPARTS)],
)
def test_the_teammate_waits_where_the_real_one_does(measured, teammate):
    """The formation (`team_view.formation` on the ball's position, pooled over the fitted
    cells, constants at the real ball's mean) within 1.5 m and 0.05 a gain of real HFO's."""
    policies = [p for t, p, c in fidelity.cells(REFERENCE, held_out=False) if t == teammate]
    real_views = [REFERENCE["cells"][teammate][p]["team_view"] for p in policies]
    centre = fit.ball_centre(real_views)
    real = fit.centred_formation(fit.team_coefficients(real_views), fit.FORMATION_FIELDS, centre)
    views = [measured[(teammate, p)]["team_view"] for p in policies]
    got = fit.centred_formation(fit.team_coefficients(views), fit.FORMATION_FIELDS, centre)
    names = list(fit.FORMATION_FIELDS.values())
    tolerances = np.array([1.5, 0.05, 1.5, 0.05, 0.05])
    missed = {
        n: (r, g)
        for n, r, g, tol in zip(names, real, got, tolerances, strict=True)
        if abs(g - r) > tol
    }
    assert not missed, f"{teammate}: (real, surrogate) {missed}"


def test_compare_applies_the_tolerances():
    real = {"goal": 0.5, "captured": 0.3, "out_of_bounds": 0.1, "out_of_time": 0.1, "cycles": 100}
    near = {
        "goal": 0.54,
        "captured": 0.27,
        "out_of_bounds": 0.1,
        "out_of_time": 0.09,
        "cycles": 114,
    }
    far = {**near, "goal": 0.56, "cycles": 84}
    assert all(ok for *_, ok in fidelity.compare(real, near).values())
    checks = fidelity.compare(real, far)
    assert not checks["goal"][2] and not checks["cycles"][2] and checks["captured"][2]


def test_the_end_zone_table_marks_each_share_against_real_hfo():
    zones = {o: [0.0] * 4 for o in fidelity.OUTCOMES}
    real = {"end_zones": {**zones, "captured": [0.2, 0.1, 0.0, 0.05]}, "held_out": False}
    reference = {"cells": {"base": {"noop": real}}}
    row = {"episodes": 100, "end_zones": {**zones, "captured": [3, 14, 0, 20]}}
    text = fidelity.end_zone_report(reference, {"surrogate": {("base", "noop"): row}})
    assert "| captured: x < 30 | captured: 30-40 | captured: 40-47 | captured: x >= 47 |" in text
    assert "| base | noop | real HFO | 0.20 | 0.10 | 0.00 | 0.05 | 0.00 |" in text
    assert "| | | surrogate | 0.03 ✗ | 0.14 ✓ | 0.00 ✓ | 0.20 ✗ | 0.00 ✓ |" in text
    without = {"cells": {"base": {"noop": {"held_out": False}}}}
    assert "no end zones" in fidelity.end_zone_report(without, {})


def test_page_is_generated_from_the_data_files(measured, identified):
    current = {cell: row for cell, row in measured.items()}
    fit = json.loads(fitted.FIT_PATH.read_text())
    policies_path = fidelity.POLICIES_PATH
    policies = json.loads(policies_path.read_text()) if policies_path.exists() else None
    meta, _ = identification.load()
    ceilings = {  # `identification.ceiling`'s shape (it is checked on made-up teammates)
        (teammate, "scripted"): {
            "identified": [teammate] * 3,
            "factors": {"real base": -0.0614, "real helios": -0.0726, "agent2d": -0.0734},
            "errors": {
                "real base": [3.39, 0.58],
                "real helios": [4.1, 0.7],
                "agent2d": [5.13, 0.71],
            },
            "model_pairs": 6400,
        }
        for teammate in fidelity.COUNTERPARTS
    }
    section = identification.section(meta, identified, ceilings)
    text = fidelity.page(REFERENCE, fit, policies, current, section)
    assert "| base | scripted | 3 | 3 of 3 | -61.4 | -72.6 | -73.4 |" in text
    assert "fitted on 6,400 pairs from every other run" in text
    assert "| base | scripted | 3.4 / 0.58 | 4.1 / 0.70 | 5.1 / 0.71 |" in text
    for teammate, label, sums in fidelity.pooled_views(REFERENCE, {}, "team_view"):
        contexts = team_view.summarize(sums)["contexts"]
        share = contexts["teammate_at_ball"]["share"]
        assert f"| {teammate} | {label} | " in text.split("## What the team model sees")[1]
        assert f"{share:.2f} ({contexts['teammate_at_ball']['speed']['mean']:.2f})" in text
    assert REFERENCE["meta"]["command"] in text and fit["meta"]["command"] in text
    assert meta["command"] in text
    for (teammate, policy), row in identified.items():
        assert f"| {teammate} | {policy} | {len(row['identified'])} | " in text
    lost = text.split("## Where play is lost")[1].split("## ")[0]
    for teammate, policy, cell in fidelity.cells(REFERENCE):
        name = f"{policy} (held out)" if cell["held_out"] else policy
        assert f"| {teammate} | {name} | real HFO, {cell['episodes']} episodes | " in text
        captured = " | ".join(f"{v:.2f}" for v in cell["end_zones"]["captured"])
        assert f"| {teammate} | {policy} | real HFO | {captured} | " in lost
    if policies is not None:
        for row in policies["policies"]:
            assert f"| {row['entry']} | {row['teammate']} | " in text


def test_the_defence_view_counts_every_in_trial_step(measured):
    """The surrogate's defence view sums the same in-trial steps as its team view, and its
    goalie stands near the goal line wherever the ball is."""
    width = 1 + 2 * len(team_view.MOVES)
    for cell, row in measured.items():
        transitions = sum(row["team_view"][i * width] for i in range(len(team_view.CONTEXTS)))
        assert row["defense_view"][0] == pytest.approx(transitions), cell
        fits, _ = defense_view.formation(row["defense_view"])
        at = np.column_stack([np.ones(len(defense_view.READ_AT)), defense_view.READ_AT])
        assert np.all(at @ fits["goalie"][0][0] > 42.0), (cell, fits["goalie"])


# Real teammates the five styles' team models do not yet pick out (identification, seed 0,
# 2 model draws of 32 runs each).
IDENTIFICATION_MISSES = {  # picks of the counterpart
    "base": "agent2d in 32 of 64",
    "helios": "helios in 44 of 64",
}


@pytest.fixture(scope="module")
def identified():
    _, cells = identification.load()
    return identification.measure(cells, jax.random.key(0), draws=2)  # the docs pool 4


def test_the_transitions_name_their_provenance():
    meta, cells = identification.load()
    assert meta["command"].startswith("otlpp calibrate ") and "--transitions" in meta["command"]
    assert re.fullmatch(r"[0-9a-f]{40}", meta["hfo_commit"])
    assert {t for t, _ in cells} == set(fidelity.COUNTERPARTS)
    for states, next_states, episodes in cells.values():
        assert states.shape == next_states.shape and len(episodes) == len(states)
        assert episodes.max() + 1 >= 4 * identification.GAMES


@pytest.mark.parametrize(
    "teammate",
    [pytest.param(t, marks=known_miss(IDENTIFICATION_MISSES, t)) for t in fidelity.COUNTERPARTS],
)
def test_the_real_teammates_are_identified(identified, teammate):
    """PLASTIC-Policy's beliefs over the five styles' team models, updated on real HFO's
    pairs, pick the counterpart style in at least IDENTIFICATION_TARGET of the runs of
    GAMES games, over every policy recorded."""
    picks = [p for (t, _), row in identified.items() if t == teammate for p in row["identified"]]
    share = identification.counterpart_shares(identified)[teammate]
    assert share >= fidelity.IDENTIFICATION_TARGET, (teammate, picks)
