"""`otlpp reproduce-hfo` against the fake server (`hfo_fakes.replay_connect`): every cell's
trials recorded once, a study whose worker died resumed to the same records as one that ran
through, the metrics and report from the run directories, and bad input refused before any
server starts."""

import json
import re
from pathlib import Path

import jax
import numpy as np
import orbax.checkpoint as ocp
import pytest
from hfo_fakes import recorded_trial, replay_connect, untrained_library

from hfo_bridge import agents, launcher, study, validate
from otlpp_jax import beliefs, checkpoint, cli, dqn, library, task
from surrogate import fidelity

ENTRIES = ("agent2d", "helios", "aut")


@pytest.fixture(scope="module")
def study_library(tmp_path_factory):
    """Three untrained entries, the counterparts of both real teammates among them."""
    config = dqn.DQNConfig(hidden_sizes=(16,), learning_starts=1, buffer_size=8, batch_size=4)
    return untrained_library(tmp_path_factory.mktemp("study-lib") / "library", config, ENTRIES)


def _study(out, library_path, **overrides):
    config = study.resolve("hfo-tiny", {"teammates": ("base",), **overrides})
    spec = study.study_spec(config, "/nowhere", library_path, ENTRIES, out)
    study.open_study(out, spec, resume=False, force=False)
    return spec


def _records(spec):
    """Every cell's records, without wall-clock time."""
    config = study.study_config(spec)
    return {
        cell: [
            {k: v for k, v in r.items() if k != "seconds"}
            for _, r in sorted(validate.read_results(study.cell_dir(spec, cell)).items())
        ]
        for cell in study.cells(config)
    }


@pytest.fixture(scope="module")
def whole(study_library, tmp_path_factory):
    """The study played through, cell after cell in this process (`play`'s workers are
    tested by the study whose worker dies)."""
    spec = _study(tmp_path_factory.mktemp("whole") / "study", study_library)
    config = study.study_config(spec)
    study.write_libraries(spec["out"], spec["library"], config)
    for cell in study.cells(config):
        study.run_cell(spec, cell, connect=replay_connect)
    return spec


def test_the_learners_take_the_studys_dqn_settings(study_library, tmp_path):
    """`--set dqn.exploration_steps=...` reaches the learners (their checkpoints' config); the
    network's shape is the library's and cannot be set."""
    spec = _study(tmp_path / "study", study_library, dqn={"exploration_steps": 7, "end_e": 0})
    study.write_libraries(spec["out"], spec["library"], study.study_config(spec))
    cell = study.Cell("base", study.NO_LIBRARY, "scratch", 0)
    study.run_cell(spec, cell, connect=replay_connect)
    path = tmp_path / "study" / cell.path / validate.LEARNER
    with ocp.CheckpointManager(path) as manager:
        step = manager.latest_step()
        meta = checkpoint.restore(manager, step, path, "learner", meta=ocp.args.JsonRestore())
    meta = meta["meta"]
    assert (meta["config"]["exploration_steps"], meta["config"]["end_e"]) == (7, 0.0)
    assert meta["config"]["hidden_sizes"] == [16]
    with pytest.raises(validate.RunError, match="cannot change for a study"):
        study.resolve("hfo-tiny", {"dqn": {"hidden_sizes": [8]}})


def test_schedule_puts_a_snapshot_before_learning_and_after_every_block():
    config = study.resolve("hfo-tiny", {"episodes": 4, "snapshot_every": 2, "snapshot_games": 1})
    assert study.schedule(config) == ["snapshot", "learn", "learn"] * 2 + ["snapshot"]


def test_every_cell_records_each_trial_once(whole):
    config = study.study_config(whole)
    records = _records(whole)
    assert len(records) == 5  # base x (PLASTIC, OTLPP) x 2 conditions + from scratch
    kinds = study.schedule(config)
    for cell, played in records.items():
        assert [r["episode"] for r in played] == list(range(len(kinds))), cell
        assert [r["kind"] for r in played] == kinds, cell
        if cell.method != "plastic":
            learned = [r for r in played if r["kind"] == "learn"]
            identified = config.identify_games if cell.method == "otlpp" else 0
            assert learned[-1]["env_steps"] == sum(r["steps"] for r in learned[identified:])
            # A snapshot learns nothing: the learner's step count stands still through it.
            last = played[-config.snapshot_games :]
            assert {r["env_steps"] for r in last} == {learned[-1]["env_steps"]}


def test_the_left_out_library_lacks_the_counterpart(whole):
    kept, _ = library.load(study.library_path(whole["out"], "base", "kept"))
    left, _ = library.load(study.library_path(whole["out"], "base", "left_out"))
    assert kept.names == ENTRIES and left.names == ("helios", "aut")
    records = _records(whole)
    for cell, played in records.items():
        if cell.method != "scratch":
            names = ENTRIES if cell.condition == "kept" else ("helios", "aut")
            assert {r["policy"] for r in played} <= set(names)


def test_a_study_whose_worker_died_resumes_to_the_same_records(
    whole, study_library, tmp_path, monkeypatch
):
    """OTLPP's worker (left-out library) dies inside its seventh trial (os._exit: no cleanup),
    two trials after its checkpoint; the study starts it again, the cell resumes from the
    checkpoint and plays those two again, and every cell ends with the records of the study
    that ran through."""
    trial_length = len(recorded_trial()[1])
    monkeypatch.setenv("FAKE_DIE_AT", str(6 * trial_length + trial_length // 2))
    monkeypatch.setenv("FAKE_DIE_IN", "left_out/otlpp")
    monkeypatch.setenv("FAKE_DIE_MARKER", str(tmp_path / "died"))
    spec = _study(tmp_path / "study", study_library)
    study.play(spec, workers=2, connect=replay_connect, progress=False)
    assert (tmp_path / "died").exists()
    cell = tmp_path / "study" / "runs" / "base" / "left_out" / "otlpp" / "seed-0"
    replaced = (cell / validate.REPLACED).read_text().splitlines()
    assert [json.loads(line)["episode"] for line in replaced] == [4, 5]
    assert _records(spec) == _records(whole)


def test_metrics_are_the_records_counted_by_hand(study_library, tmp_path):
    """A cell's records written by hand (random outcomes and speeds), its metrics rows
    against a plain count over the schedule."""
    spec = _study(tmp_path / "study", study_library, episodes=6, snapshot_every=2, window=3)
    config = study.study_config(spec)
    cell = study.Cell("base", "kept", "otlpp", 0)
    out = tmp_path / "study" / cell.path
    out.mkdir(parents=True)
    rng = np.random.default_rng(0)
    kinds = study.schedule(config)
    for episode, kind in enumerate(kinds):
        validate.append_result(
            out,
            {
                "episode": episode,
                "kind": kind,
                "status": str(rng.choice(["GOAL", "CAPTURED_BY_DEFENSE", "OUT_OF_TIME"])),
                "steps": int(rng.integers(20, 90)),
                "seconds": float(rng.uniform(0.05, 0.3)),
                "policy": str(rng.choice(ENTRIES)),
            },
        )
    records = [validate.read_results(out)[i] for i in range(len(kinds))]
    rows = study.cell_rows(spec, cell)
    assert [r["snapshot"] for r in rows] == list(range(config.num_snapshots))
    learned, games = [], []
    for record in records + [None]:
        if record is not None and record["kind"] == "snapshot":
            games.append(record)
            continue
        if games:  # a snapshot just ended
            row = rows[len(learned) // config.snapshot_every]
            goals = [g["status"] == "GOAL" for g in games]
            assert (row["goals"], row["games"]) == (sum(goals), config.snapshot_games)
            assert row["episode"] == len(learned)
            assert row["identified"] == (learned[-1]["policy"] if learned else None)
            window = [r["status"] == "GOAL" for r in learned[-config.window :]]
            every = [r["status"] == "GOAL" for r in learned]
            assert row["online_goal_fraction"] == (np.mean(window) if window else None)
            assert row["online_goal_fraction_all"] == (np.mean(every) if every else None)
            steps, seconds = sum(g["steps"] for g in games), sum(g["seconds"] for g in games)
            assert row["steps_per_second"] == round(steps / seconds, 1)
            games = []
        if record is not None:
            learned.append(record)
    shuffled = study.Cell("base", "kept", "plastic", 0)
    (tmp_path / "study" / shuffled.path).mkdir(parents=True)
    for episode, record in enumerate(records[1:] + records[:1]):
        validate.append_result(tmp_path / "study" / shuffled.path, {**record, "episode": episode})
    with pytest.raises(validate.RunError, match="do not follow the study's schedule"):
        study.cell_rows(spec, shuffled)


def test_a_complete_study_starts_no_worker(whole, monkeypatch):
    """Resuming a finished study plays nothing and starts no process (it used to start a
    worker per cell to find each complete)."""

    def no_process(*args, **kwargs):
        pytest.fail("a worker was started for a complete cell")

    monkeypatch.setattr(study.multiprocessing.context.SpawnProcess, "start", no_process)
    study.play(whole, workers=2, connect=replay_connect, progress=False)


def test_report_and_figure_from_the_study(whole, tmp_path):
    text = study.write_outputs({**whole, "command": "otlpp reproduce-hfo (test)"})
    config = study.study_config(whole)
    rows = json.loads((Path(whole["out"]) / "metrics.json").read_text())
    assert len(rows) == 5 * config.num_snapshots
    # One seed: no ±. The scripted rule's column is the committed real reference's.
    rule = fidelity.load_reference()["cells"]["base"]["scripted"]["goal"]
    assert f"| base | OTLPP | 1.00 | 1.00 | 1.00 | 0.40 | {rule:.2f} |" in text
    assert "| base | from scratch |" in text
    assert re.search(r"\| base \| kept \| OTLPP \| (agent2d|helios|aut) 1 \|", text)
    assert text.index("| base | kept | PLASTIC-Policy |") < text.index("| base | kept | OTLPP |")
    assert (Path(whole["out"]) / "figures" / study.FIGURE).is_file()
    assert (Path(whole["out"]) / "metrics.csv").read_text().count("\n") == len(rows) + 1
    cli.main(["report", whole["out"], "--page", str(tmp_path / "hfo_study.md")])
    body = (tmp_path / "hfo_study.md").read_text().split("\n\n", 2)[2]
    assert "](hfo_study_learning_curves.png)" in body
    assert (tmp_path / "hfo_study_learning_curves.png").is_file()
    assert body.replace("](hfo_study_", "](figures/") == text.split("\n\n", 1)[1]
    # The jump-start column is the first snapshot after learning began, not snapshot 0.
    marked = [{**r, "goal_fraction": {0: 0.0, 1: 0.5}.get(r["snapshot"], 1.0)} for r in rows]
    marked_text = study.report({**whole, "command": "otlpp reproduce-hfo (test)"}, marked)
    assert f"| base | OTLPP | 1.00 | 1.00 | 0.50 | 0.40 | {rule:.2f} |" in marked_text
    assert f"first after learning began (episode {config.snapshot_every}" in marked_text


def test_a_study_of_some_methods_and_conditions_plays_and_reports_only_those(
    study_library, tmp_path
):
    """`--set methods=[...]` and `conditions=[...]` (an experiment on one method) play only
    their cells, and the report and figure show only them."""
    spec = _study(
        tmp_path / "study", study_library, methods=["otlpp", "scratch"], conditions=["left_out"]
    )
    config = study.study_config(spec)
    assert [(c.method, c.condition) for c in study.cells(config)] == [
        ("otlpp", "left_out"),
        ("scratch", study.NO_LIBRARY),
    ]
    study.write_libraries(spec["out"], spec["library"], config)
    study.play(spec, workers=1, connect=replay_connect, progress=False)
    text = study.write_outputs({**spec, "command": "otlpp reproduce-hfo (test)"})
    assert sorted(p.name for p in (Path(spec["out"]) / "runs" / "base").iterdir()) == [
        "left_out",
        "none",
    ]
    assert "| base | OTLPP |" in text and "| base | from scratch |" in text
    assert "| base | PLASTIC-Policy |" not in text and "kept in the library" not in text
    assert "| base | left_out | OTLPP |" in text


def test_snapshot_games_play_the_greedy_policy_and_learn_nothing(study_library):
    """A snapshot trial acts greedily (no exploration key drawn) and leaves the learner's
    state and PLASTIC's beliefs as they were; a learning trial is the agent's own."""
    lib, config = validate.load_library(study_library)
    learner = agents.LearnerAgent(jax.random.key(0), config)
    plastic = agents.PlasticAgent(lib)
    obs = np.random.default_rng(1).uniform(-1, 1, (6, task.NUM_FEATURES)).astype(np.float32)
    for agent in (learner, plastic):
        wrapped = agents.SnapshotAgent(agent, ["snapshot", "learn"])
        wrapped.begin(0)
        before = jax.tree.map(np.array, agent.state())
        greedy = agent.greedy()
        for s, s_next in zip(obs[:-1], obs[1:], strict=True):
            assert wrapped.act(s, None) == greedy(s)
            wrapped.observe(s, 0, 0.0, s_next, False, False, False, key=jax.random.key(2))
        jax.tree.map(np.testing.assert_array_equal, jax.tree.map(np.asarray, agent.state()), before)
        assert wrapped.summary()["kind"] == "snapshot"
        wrapped.begin(1)
        still = np.zeros(task.NUM_FEATURES, np.float32)  # what the first team model predicts
        wrapped.observe(still, 0, 0.0, still, False, False, False, key=jax.random.key(2))
        assert wrapped.summary()["kind"] == "learn"
    assert learner.step == 1
    assert not np.allclose(plastic.beliefs, beliefs.uniform(len(lib)))


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--preset", "hfo-huge"], "unknown preset 'hfo-huge'"),
        (["--teammates", "base,messi"], "unknown: ['messi']"),
        (["--seeds", "0"], "seeds must be >= 1; got 0"),
        (["--set", "episodes=5"], "episodes=5 must be a multiple of snapshot_every=2"),
        (["--set", "colour=red"], "unknown study keys ['colour']"),
        (["--set", "window=wide"], "window='wide' has the wrong type"),
        (["--set", 'methods=["otlpp", "dqn"]'], "methods=['otlpp', 'dqn']: need distinct ones"),
        (["--set", "conditions=[]"], "conditions=[]: need distinct ones of"),
    ],
)
def test_bad_input_is_refused_before_any_server_starts(
    args, message, study_library, tmp_path, monkeypatch
):
    monkeypatch.setattr(launcher.Server, "start", lambda self: pytest.fail("server started"))
    out = tmp_path / "study"
    command = ["reproduce-hfo", "--preset", "hfo-tiny", "--library", str(study_library)]
    with pytest.raises(SystemExit) as error:
        cli.main([*command, "--hfo-root", str(tmp_path), "--out", str(out), *args])
    assert message in str(error.value)
    assert not out.exists()


def test_a_library_of_other_dimensions_is_refused(tmp_path):
    untrained_library(tmp_path / "lib", dqn.DQNConfig(hidden_sizes=(4,), num_features=5), ["x"])
    with pytest.raises(SystemExit, match="trained for 5 features"):
        cli.main(
            ["reproduce-hfo", "--library", str(tmp_path / "lib"), "--out", str(tmp_path / "s")]
        )


def test_a_directory_of_another_study_or_none_is_refused_untouched(study_library, tmp_path):
    spec = _study(tmp_path / "study", study_library)
    before = (tmp_path / "study" / study.STUDY).read_text()
    other = {**spec, "config": {**spec["config"], "episodes": 8}}
    with pytest.raises(validate.RunError, match="already holds a study"):
        study.open_study(tmp_path / "study", other, resume=False, force=False)
    with pytest.raises(validate.RunError, match="config.episodes"):
        study.open_study(tmp_path / "study", other, resume=True, force=False)
    assert (tmp_path / "study" / study.STUDY).read_text() == before
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("mine")
    for force in (False, True):
        with pytest.raises(validate.RunError, match="not a reproduce-hfo study"):
            study.open_study(tmp_path / "mine", spec, resume=False, force=force)
    assert [p.name for p in (tmp_path / "mine").iterdir()] == ["notes.txt"]


@pytest.mark.hfo
def test_hfo_tiny_study_in_real_hfo(hfo_root, study_library, tmp_path):
    """The hfo-tiny preset end to end with real servers, two at once: every cell complete,
    a metrics row per cell and snapshot, the report written (149 s on 2 cores beside
    a fit, 2026-12-21)."""
    out = tmp_path / "study"
    cli.main(
        [
            "reproduce-hfo",
            "--hfo-root",
            hfo_root,
            "--library",
            str(study_library),
            "--preset",
            "hfo-tiny",
            "--workers",
            "2",
            "--out",
            str(out),
        ]
    )
    config = study.resolve("hfo-tiny")
    rows = json.loads((out / "metrics.json").read_text())
    assert len(rows) == len(study.cells(config)) * config.num_snapshots
    assert {r["teammate"] for r in rows} == {"base", "helios"}
    assert all(0.0 <= r["goal_fraction"] <= 1.0 for r in rows)
    assert "## Counterpart left out" in (out / "report.md").read_text()


def test_a_library_without_a_counterpart_is_refused(study_library, tmp_path):
    lib, config = library.load(study_library)
    library.save(tmp_path / "lib", library.select(lib, ["helios", "aut"]), config)
    with pytest.raises(SystemExit, match="needs 'agent2d' \\(the counterpart of base\\)"):
        cli.main(["reproduce-hfo", "--library", str(tmp_path / "lib"), "--out", str(tmp_path)])


def test_resume_lets_seeds_grow_and_force_starts_afresh(study_library, tmp_path):
    spec = _study(tmp_path / "study", study_library)
    (tmp_path / "study" / "runs").mkdir()
    more = {**spec, "config": {**spec["config"], "seeds": 2}}
    study.open_study(tmp_path / "study", more, resume=True, force=False)
    with pytest.raises(validate.RunError, match="config.seeds"):
        study.open_study(tmp_path / "study", spec, resume=True, force=False)
    with pytest.raises(validate.RunError, match="pick one"):
        study.open_study(tmp_path / "study", spec, resume=True, force=True)
    inside = {**spec, "library": str(tmp_path / "study" / "libraries" / "base-kept")}
    with pytest.raises(validate.RunError, match="lies inside --out"):
        study.open_study(tmp_path / "study", inside, resume=False, force=True)
    assert (tmp_path / "study" / "runs").is_dir()
    study.open_study(tmp_path / "study", spec, resume=False, force=True)
    assert [p.name for p in (tmp_path / "study").iterdir()] == [study.STUDY]


def test_a_study_saved_before_methods_and_conditions_existed_resumes(study_library, tmp_path):
    """A study.json without the keys added since (methods, conditions) played their
    defaults: resuming it with those defaults is the same study; with others it is not."""
    spec = _study(tmp_path / "study", study_library)
    path = tmp_path / "study" / study.STUDY
    old = json.loads(path.read_text())
    for key in ("methods", "conditions"):
        del old["config"][key]
    path.write_text(json.dumps(old))
    study.open_study(tmp_path / "study", spec, resume=True, force=False)
    path.write_text(json.dumps(old))
    fewer = {**spec, "config": {**spec["config"], "methods": ["otlpp"]}}
    with pytest.raises(validate.RunError, match="config.methods"):
        study.open_study(tmp_path / "study", fewer, resume=True, force=False)
