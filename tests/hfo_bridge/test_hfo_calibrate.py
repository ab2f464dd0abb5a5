"""`otlpp calibrate` without a server: what a recorded episode holds (against the fake),
how a reference cell pools records, bad input refused before anything starts, and a script
without a `__main__` guard told so at once instead of restarting servers."""

import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from hfo_fakes import FakeHFO, FakeServer, recorded_trial

from hfo_bridge import agents, calibrate, validate
from hfo_bridge.env import HFOEnv
from hfo_bridge.link import LocalLink
from otlpp_jax import cli, task
from surrogate import calibration, defense_view, team_view

A = task.Action


def _go_to_goal(key, features):
    return A.GO_TO_GOAL  # one cycle per step: the k-th observation is the k-th recorded state


def test_recorded_episode_holds_actions_end_and_team_view(trace):
    rows = trace["teammate"] == "base"
    features, statuses = trace["next_features"][rows], trace["status"][rows]
    server = FakeServer(9000)

    def connect(spec, port, seed, in_process):
        return server, HFOEnv(LocalLink(FakeHFO(features, statuses)))

    records = []
    agent = agents.RecordingAgent(agents.FunctionAgent(_go_to_goal), transitions=True)
    validate.run_episodes(
        {"out": ".", "seed": 0}, range(2), agent=agent, on_record=records.append, connect=connect
    )
    selected = features[:, list(task.SELECTED_FEATURES)]
    ends = np.flatnonzero(statuses != task.Status.IN_GAME)
    # HFO's first observation is the server's current state (index 0); step k observes k.
    starts = [0, ends[0] + 1]
    for record, start, end in zip(records, starts, ends[:2], strict=True):
        steps = end - start + 1
        assert record["steps"] == steps
        assert record["actions"] == [steps if a == A.GO_TO_GOAL else 0 for a in A]
        pairs = np.arange(start, end)  # in-trial (s, s'): every step but the last
        want = team_view.sums(selected[pairs], selected[pairs + 1], np.ones(len(pairs), bool))
        np.testing.assert_allclose(record["team_view"], want, rtol=1e-4, atol=1e-3)
        pairs_kept = record["transitions"]
        np.testing.assert_allclose(pairs_kept["states"], selected[pairs], atol=5e-5)
        np.testing.assert_allclose(pairs_kept["next_states"], selected[pairs + 1], atol=5e-5)
        # The defence view: the same in-trial steps' first observations, all 24 features.
        defence = np.sum(np.asarray(defense_view.terms(features[pairs])), axis=0)
        np.testing.assert_allclose(record["defense_view"], defence, rtol=1e-4, atol=1e-2)
        ball = [
            task.unnormalize(selected[end, 3], *task.X_RANGE),
            task.unnormalize(selected[end, 4], *task.Y_RANGE),
        ]
        np.testing.assert_allclose(record["end_ball"], ball, atol=1e-3)


def test_a_try_cut_short_by_a_server_death_leaves_no_trace_in_the_record():
    """A recording agent's episode replayed after its server died mid-trial is recorded as
    if the death had not happened (nothing of the dead try's steps stays in it)."""
    features, statuses = recorded_trial()

    def play(down_at):
        servers = []

        def connect(spec, port, seed, in_process):
            dies = down_at if not servers else None
            servers.append(FakeServer(9000))
            return servers[-1], HFOEnv(LocalLink(FakeHFO(features, statuses, dies)))

        records = []
        agent = agents.RecordingAgent(agents.FunctionAgent(_go_to_goal), transitions=True)
        restarts = validate.run_episodes(
            {"out": ".", "seed": 0},
            range(1),
            agent=agent,
            on_record=records.append,
            connect=connect,
        )
        return restarts, {k: v for k, v in records[0].items() if k not in ("seconds", "port")}

    assert play(None)[0] == 0
    restarts, record = play(5)
    assert restarts == 1
    assert record == play(None)[1]


def test_transitions_arrays_stack_each_cells_pairs_in_play_order():
    rng = np.random.default_rng(0)
    lengths = {("base", "scripted"): [3, 5], ("helios", "scripted"): [4]}
    cells = {
        cell: [
            {
                "transitions": {
                    f: rng.uniform(-1, 1, (n, task.NUM_FEATURES)).tolist()
                    for f in ("states", "next_states")
                }
            }
            for n in ns
        ]
        for cell, ns in lengths.items()
    }
    arrays = calibrate.transitions_arrays(cells)
    for (teammate, policy), records in cells.items():
        name = f"{teammate}/{policy}"
        assert arrays[f"{name}/states"].dtype == np.float16
        want = np.concatenate([r["transitions"]["next_states"] for r in records])
        np.testing.assert_allclose(arrays[f"{name}/next_states"], want, atol=1e-3)
        episodes = [i for i, n in enumerate(lengths[(teammate, policy)]) for _ in range(n)]
        assert arrays[f"{name}/episodes"].tolist() == episodes


def test_records_without_a_defence_view_give_a_cell_without_one():
    """Episodes recorded before the defence view (2026-12-18) still make a cell."""
    record = {"status": "GOAL", "steps": 5, "cycles": 9, "seconds": 1.0, "end_ball": [50.0, 0]}
    record |= {"actions": [1] * task.NUM_ACTIONS, "team_view": [1.0] * team_view.NUM_TERMS}
    with_view = {**record, "defense_view": [2.0] * defense_view.NUM_TERMS}
    assert "defense_view" not in calibrate.reference_cell([record, with_view], "noop")
    pooled = calibrate.reference_cell([with_view, with_view], "noop")
    assert pooled["defense_view"] == [4.0] * defense_view.NUM_TERMS


END_X = [50, 51, 52, 10, 35, 35, 44, 48, 5, 31]  # the ball's x as each record's trial ended


def test_reference_cell_pools_records():
    statuses = ["GOAL"] * 3 + ["CAPTURED_BY_DEFENSE"] * 5 + ["OUT_OF_TIME"] * 2
    records = [
        {
            "status": s,
            "steps": 10 + i,
            "cycles": 20 + 2 * i,
            "seconds": 1.0,
            "actions": [1] * task.NUM_ACTIONS,
            "team_view": [float(i)] * team_view.NUM_TERMS,
            "end_ball": [x, 0.0],
        }
        for i, (s, x) in enumerate(zip(statuses, END_X, strict=True))
    ]
    cell = calibrate.reference_cell(records, "chaser")
    assert cell["episodes"] == 10 and cell["held_out"]
    assert (cell["goal"], cell["captured"], cell["out_of_bounds"], cell["out_of_time"]) == (
        0.3,
        0.5,
        0.0,
        0.2,
    )
    assert cell["ci95"]["captured"] == list(validate.wilson_interval(5, 10))
    cycles = np.array([r["cycles"] for r in records])
    assert cell["cycles"] == cycles.mean() and cell["cycles_sd"] == pytest.approx(
        cycles.std(ddof=1)
    )
    assert cell["actions"] == [10] * task.NUM_ACTIONS
    assert cell["team_view"] == [45.0] * team_view.NUM_TERMS
    # zones x < 30, 30-40, 40-47, >= 47: the goals all by the goal, captures spread out
    assert cell["end_zones"] == {
        "goal": [0, 0, 0, 0.3],
        "captured": [0.1, 0.2, 0.1, 0.1],
        "out_of_bounds": [0, 0, 0, 0],
        "out_of_time": [0.1, 0.1, 0, 0],
    }
    assert not calibrate.reference_cell(records, "scripted")["held_out"]


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--policies", "noop", "dance"], "unknown policy 'dance'; valid: \\['chaser'"),
        (["--teammates", "gliders"], "unknown teammate 'gliders'; valid: base, helios"),
        (["--episodes", "0"], "--episodes must be positive, got 0"),
        (["--workers", "0"], "--workers must be >= 1, got 0"),
        (["--write-transitions", "t.npz"], "--write-transitions needs --transitions"),
        ([], "is not a directory"),
    ],
)
def test_bad_input_is_refused_before_anything_starts(tmp_path, extra, message):
    out = tmp_path / "cal"
    argv = ["calibrate", "--hfo-root", str(tmp_path / "nohfo"), "--out", str(out), *extra]
    with pytest.raises(SystemExit, match=f"otlpp calibrate: .*{message}"):
        cli.main(argv)
    assert not out.exists()


def test_policies_are_the_surrogates():
    assert set(calibration.HELD_OUT_POLICIES) < set(calibration.POLICIES)
    assert len(set(calibration.POLICIES) - set(calibration.HELD_OUT_POLICIES)) >= 4


UNGUARDED = {
    "link": """
        from hfo_bridge.link import ProcessLink

        class Server:  # what ProcessLink needs of a started server
            root, config_dir, port, team_name = "/nonexistent", "/nonexistent", 6000, "base_left"
            log_dir, game_log_dir = LOGS, None

        ProcessLink(Server(), timeout=60)
    """,
    "workers": """
        from hfo_bridge import validate

        validate.run_workers({"out": OUT, "seed": 0, "method": "fixed"}, [0], 1, port=45000)
    """,
}


@pytest.mark.parametrize("path", sorted(UNGUARDED))
def test_script_without_main_guard_is_told_at_once(tmp_path, path):
    """A user's script that starts the bridge at import time: its spawned child imports it
    again and fails; the parent says so (no retries) and names the fix."""
    (tmp_path / "logs").mkdir()
    script = tmp_path / "user_script.py"
    header = (
        f"LOGS = __import__('pathlib').Path({str(tmp_path / 'logs')!r})\nOUT = {str(tmp_path)!r}\n"
    )
    script.write_text(header + textwrap.dedent(UNGUARDED[path]))
    start = time.monotonic()
    result = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, timeout=120, cwd=tmp_path
    )
    assert result.returncode != 0
    assert "ChildStartError" in result.stderr
    assert 'keep that code under `if __name__ == "__main__":`' in result.stderr
    assert result.stderr.count("ChildStartError:") == 1
    assert time.monotonic() - start < 100


def test_resume_continues_the_cells_there_and_starts_the_new_ones(tmp_path):
    """A policy added to a finished calibration: --resume keeps the old cell's records and
    starts the new cell; a resume over an empty OUT is refused (a mistyped --out)."""
    old, new = (calibrate.cell_spec("/hfo", "base", p, 3, 0, tmp_path) for p in ("noop", "shooter"))
    calibrate.open_cells([old], resume=False)
    validate.append_result(old["out"], {"episode": 0, "status": "GOAL"})
    remaining = calibrate.open_cells([old, new], resume=True)
    assert remaining == [[1, 2], [0, 1, 2]]
    assert (Path(new["out"]) / validate.RUN).exists()
    with pytest.raises(validate.RunError, match="no calibration run to continue"):
        calibrate.open_cells(
            [calibrate.cell_spec("/hfo", "base", "noop", 3, 0, tmp_path / "x")], True
        )


def test_the_data_file_names_the_command_line_it_was_given(monkeypatch, tmp_path):
    """What a data file records as its maker is the argv `otlpp` ran with (quoted as a shell
    would need it), also when called as `cli.main(argv)` from Python."""
    seen = []
    monkeypatch.setattr(calibrate, "calibrate", seen.append)
    out = str(tmp_path / "a run")
    cli.main(["calibrate", "--hfo-root", "/hfo", "--out", out, "--transitions"])
    assert seen[0].command_line == f"otlpp calibrate --hfo-root /hfo --out '{out}' --transitions"
