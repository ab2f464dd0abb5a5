"""A learner's `--resume` against the fake server: a run interrupted mid-way and resumed ends
where an uninterrupted run with the same seed does (learner state and every record), and a
missing or damaged checkpoint is a clear error that changes nothing in the run directory."""

import dataclasses
import json
import shutil

import jax
import numpy as np
import pytest
from hfo_fakes import FakeHFO, FakeServer, recorded_trial

from hfo_bridge import validate
from hfo_bridge.env import HFOEnv
from hfo_bridge.link import LocalLink


class Crash(Exception):
    """The validation process dies."""


class CrashingHFO(FakeHFO):
    """A fake whose process dies at cycle `crash_at`."""

    def __init__(self, features, statuses, crash_at):
        super().__init__(features, statuses)
        self.crash_at = crash_at

    def step(self):
        if self.cycle == self.crash_at:
            raise Crash
        return super().step()


@pytest.fixture(scope="module")
def trial():
    """One recorded trial: a fake replaying it starts every episode alike, so a resumed run
    on a new server sees what an uninterrupted one does."""
    return recorded_trial()


def _connect(trial, crash_at=None):
    def connect(spec, port, seed, in_process):
        fake = FakeHFO(*trial) if crash_at is None else CrashingHFO(*trial, crash_at)
        return FakeServer(9000), HFOEnv(LocalLink(fake))

    return connect


def _spec(out, library, method, episodes=8):
    out.mkdir()
    return {
        "out": str(out),
        "library": str(library),
        "method": method,
        "policy": None,
        "episodes": episodes,
        "seed": 0,
        "identify_games": 2,
    }


def _played(out):
    """The records without their wall-clock time."""
    records = sorted(validate.read_results(out).items())
    return [{k: v for k, v in r.items() if k != "seconds"} for _, r in records]


def _saved_state(spec):
    """The learner state of the run's latest checkpoint, and its episodes."""
    library, config = validate.load_library(spec["library"])
    config = dataclasses.replace(config, **spec.get("dqn", {}))
    agent = validate.make_agent(spec, library, config, None)
    _, episodes = validate.restore_learner(spec["out"], agent, config)
    return agent.state(), episodes


BLOCK = {"train_frequency": 4, "gradient_steps": 4}  # 4 updates every 4 steps


@pytest.mark.parametrize(("method", "dqn"), [("scratch", {}), ("otlpp", {}), ("scratch", BLOCK)])
def test_interrupted_learner_resumes_where_it_stopped(trial, small_library, tmp_path, method, dqn):
    """Also with 4 updates a call, checkpointed with a block's transitions pending."""
    whole = {**_spec(tmp_path / "whole", small_library, method), "dqn": dqn}
    validate.run_learner(whole, connect=_connect(trial), checkpoint_every=3)
    cut = {**_spec(tmp_path / "cut", small_library, method), "dqn": dqn}
    crash_at = 5 * len(trial[1]) + 2  # in episode 5: 0-4 recorded, checkpoint after 3
    with pytest.raises(Crash):
        validate.run_learner(cut, connect=_connect(trial, crash_at), checkpoint_every=3)
    assert sorted(validate.read_results(cut["out"])) == list(range(5))
    assert _saved_state(cut)[1] == 3
    validate.run_learner(cut, connect=_connect(trial), checkpoint_every=3)

    played = _played(cut["out"])
    assert played == _played(whole["out"])
    learned = played[2:] if method == "otlpp" else played  # OTLPP learns after 2 games
    assert played[-1]["env_steps"] == sum(r["steps"] for r in learned)
    assert played[-1]["updates"] > played[3]["updates"] > 0  # continued, not restarted
    replaced = (tmp_path / "cut" / validate.REPLACED).read_text().splitlines()
    assert [json.loads(line)["episode"] for line in replaced] == [3, 4]  # played again
    (state, episodes), (expected, expected_episodes) = _saved_state(cut), _saved_state(whole)
    assert episodes == expected_episodes == 8
    jax.tree.map(np.testing.assert_array_equal, state, expected)
    if dqn:
        checkpointed = sum(r["steps"] for r in played[:3])  # scratch learns every step
        assert checkpointed % dqn["train_frequency"], "the checkpoint is mid-block"


def test_a_checkpoint_of_another_block_size_is_refused(trial, small_library, tmp_path):
    """Its pending transitions have another shape: a clear error naming the setting."""
    spec = {**_spec(tmp_path / "run", small_library, "scratch", episodes=2), "dqn": BLOCK}
    validate.run_learner(spec, connect=_connect(trial))
    library, config = validate.load_library(spec["library"])
    other = dataclasses.replace(config, train_frequency=8, gradient_steps=8)
    agent = validate.make_agent(spec, library, other, None)
    with pytest.raises(validate.RunError, match="train_frequency=4 but the config has"):
        validate.restore_learner(spec["out"], agent, other)


def _files(out):
    return {p: p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}


def test_missing_or_damaged_checkpoint_is_a_clear_error_that_changes_nothing(
    trial, small_library, tmp_path
):
    spec = _spec(tmp_path / "run", small_library, "scratch", episodes=2)
    validate.run_learner(spec, connect=_connect(trial))
    spec["episodes"] = 4
    out = tmp_path / "run"
    for file in (out / validate.LEARNER / "2" / "state").rglob("*"):
        if file.is_file():
            file.write_bytes(b"damaged")
    before = _files(out)
    with pytest.raises(validate.RunError, match="damaged or unreadable learner checkpoint"):
        validate.run_learner(spec, connect=_connect(trial))
    assert _files(out) == before
    shutil.rmtree(out / validate.LEARNER)
    before = _files(out)
    with pytest.raises(validate.RunError, match="no learner checkpoint"):
        validate.run_learner(spec, connect=_connect(trial))
    assert _files(out) == before and sorted(validate.read_results(out)) == [0, 1]
