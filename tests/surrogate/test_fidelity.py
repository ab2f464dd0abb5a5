"""The surrogate against the committed real-HFO reference (`surrogate/data/hfo_reference.json`,
written by `otlpp calibrate`): every cell, the held-out policies too, has each outcome fraction
within 0.05 of real HFO and its mean episode length within 15% (`surrogate.fidelity`)."""

import json
import re

import numpy as np
import pytest

from surrogate import calibration, fidelity, fitted

REFERENCE = fidelity.load_reference()
EPISODES = 1000  # surrogate episodes a cell: a standard error of at most 0.016 a fraction
# Cells the surrogate misses today (issue 13 open; docs/fidelity.md has the figures). Strict:
# a cell that starts meeting its targets fails here until it is taken off this list.
KNOWN_MISSES = {
    ("base", "noop"): "goal 0.33 vs 0.23, captured 0.36 vs 0.55, out of time 0.16 vs 0.08",
    ("base", "scripted"): "goal 0.42 vs 0.47",
    ("base", "random"): "goal 0.30 vs 0.24, captured 0.59 vs 0.65; 90 cycles vs 75",
    ("base", "chaser"): "goal 0.64 vs 0.21, captured 0.28 vs 0.71",
    ("helios", "noop"): "out of time 0.33 vs 0.05: balls left at the idle agent's feet",
    ("helios", "scripted"): "out of bounds 0.14 vs 0.08",
    ("helios", "random"): "goal 0.52 vs 0.42, captured 0.39 vs 0.51",
    ("helios", "passer"): "goal 0.56 vs 0.64, captured 0.33 vs 0.27",
    ("helios", "chaser"): "goal 0.74 vs 0.26, captured 0.19 vs 0.67",
}
CELLS = [
    pytest.param(
        teammate,
        policy,
        marks=[pytest.mark.xfail(strict=True, reason=KNOWN_MISSES[(teammate, policy)])]
        if (teammate, policy) in KNOWN_MISSES
        else [],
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


@pytest.mark.parametrize("teammate, policy", CELLS)
def test_surrogate_meets_the_targets(measured, teammate, policy):
    cell = REFERENCE["cells"][teammate][policy]
    checks = fidelity.compare(cell, measured[(teammate, policy)])
    missed = {k: f"real {r:.3f}, surrogate {s:.3f}" for k, (r, s, ok) in checks.items() if not ok}
    assert not missed, f"{teammate} x {policy}: {missed}"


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


def test_page_is_generated_from_the_data_files(measured):
    current = {cell: row for cell, row in measured.items()}
    fit = json.loads(fitted.FIT_PATH.read_text())
    policies_path = fidelity.POLICIES_PATH
    policies = json.loads(policies_path.read_text()) if policies_path.exists() else None
    text = fidelity.page(REFERENCE, fit, policies, current)
    assert REFERENCE["meta"]["command"] in text and fit["meta"]["command"] in text
    for teammate, policy, cell in fidelity.cells(REFERENCE):
        name = f"{policy} (held out)" if cell["held_out"] else policy
        assert f"| {teammate} | {name} | real HFO, {cell['episodes']} episodes | " in text
    if policies is not None:
        for row in policies["policies"]:
            assert f"| {row['entry']} | {row['teammate']} | " in text
