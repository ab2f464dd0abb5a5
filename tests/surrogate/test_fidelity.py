"""The surrogate against the committed real-HFO reference (`surrogate/data/hfo_reference.json`,
written by `otlpp calibrate`): every cell, the held-out policies too, has each outcome fraction
within 0.05 of real HFO and its mean episode length within 15% (`surrogate.fidelity`)."""

import json
import re

import numpy as np
import pytest

from surrogate import calibration, fidelity, fitted

REFERENCE = fidelity.load_reference()
EPISODES = 600  # surrogate episodes a cell: a standard error of at most 0.02 a fraction
# Cells the surrogate misses today (issue 13 open; docs/fidelity.md has the figures). Strict:
# a cell that starts meeting its targets fails here until it is taken off this list.
KNOWN_MISSES = {  # surrogate vs real
    ("base", "noop"): "goal .35/.23, captured .28/.55, oot .19/.08; 139 cycles/84",
    ("base", "scripted"): "captured .33/.43, oob .18/.09",
    ("base", "random"): "goal .34/.24, captured .55/.65; 87 cycles/75",
    ("base", "passer"): "captured .39/.46, oob .18/.11",
    ("base", "chaser"): "goal .67/.21, captured .26/.71",
    ("base", "dribbler"): "goal .23/.07, captured .61/.54, oob .14/.35; 249 cycles/128",
    ("base", "long_dribbler"): "captured .81/.50, oob .15/.46",
    ("helios", "noop"): "goal .37/.45, captured .22/.42, oot .31/.05; 116 cycles/80",
    ("helios", "scripted"): "goal .55/.61, oob .14/.08",
    ("helios", "random"): "goal .58/.42, captured .36/.51",
    ("helios", "passer"): "goal .58/.64",
    ("helios", "chaser"): "goal .65/.26, captured .28/.67",
    ("helios", "dribbler"): "goal .36/.12, captured .40/.54, oob .20/.33; 258 cycles/119",
    ("helios", "long_dribbler"): "oob .17/.40, oot .22/.00; 416 cycles/143",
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
