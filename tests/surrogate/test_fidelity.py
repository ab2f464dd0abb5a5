"""The surrogate against real HFO: outcome fractions and episode lengths of fixed policies.

Reference figures were measured on real HFO with --fullstate, base teammate and defenders
(`surrogate.calibration.HFO_REFERENCE`); the surrogate's agent2d style must land within 0.10
of each outcome fraction and within 30% of the episode length, row by row.
"""

import pytest

import surrogate
from surrogate import calibration

TOLERANCE = 0.10
LENGTH_TOLERANCE = 0.30
NUM_EPISODES = 500


@pytest.fixture(scope="module")
def agent2d():
    return surrogate.make("agent2d")


@pytest.mark.parametrize("policy", sorted(calibration.HFO_REFERENCE))
def test_outcomes_match_real_hfo(agent2d, policy):
    env, params = agent2d
    measured = calibration.outcomes(env, params, policy, num_episodes=NUM_EPISODES, seed=0)
    reference = calibration.HFO_REFERENCE[policy]
    assert measured["unfinished"] == 0
    for outcome in calibration.OUTCOMES:
        assert abs(measured[outcome] - reference[outcome]) <= TOLERANCE, (
            f"{policy}: {outcome} {measured[outcome]:.2f} vs real HFO {reference[outcome]:.2f}"
        )
    ratio = measured["cycles"] / reference["cycles"]
    assert abs(ratio - 1.0) <= LENGTH_TOLERANCE, f"{policy}: episode length ratio {ratio:.2f}"
