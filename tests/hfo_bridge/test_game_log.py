"""Real HFO's own logs read back (`hfo_bridge.game_log`), on an excerpt of a real run: the
always-DRIBBLE agent with base, 21 cycles ending in a goal (rcssserver's game and command
logs and the agent client's log, gzipped). Each reader is checked against another log or
against rcssserver's physics, not against numbers typed in.

The excerpt: a server started with `game_logs` (what `--game-logs` does; HFO b8b2a1d, seed 5,
2026-12-22) and 100 episodes of `calibration.POLICIES["dribbler"]`; kept are the .rcg's first
three lines and its show lines of cycles 4590-4610, and the .rcl's and agent log's lines of
those cycles."""

from pathlib import Path

import numpy as np
import pytest
from hfo_fakes import partial_root

from hfo_bridge import game_log, launcher, validate
from hfo_bridge.env import HFOEnv
from otlpp_jax import task
from surrogate import physics

DATA = Path(__file__).parent / "data" / "game_log"
AGENT = ("base_left", 11)


@pytest.fixture(scope="module")
def game():
    return game_log.read_game(DATA / "goal.rcg.gz")


@pytest.fixture(scope="module")
def commands():
    return game_log.read_commands(DATA / "goal.rcl.gz")


def test_game_log_rows_follow_rcssserver_motion(game, commands):
    """rcssserver moves an object by its velocity, then decays it; the log shows the decayed
    velocity. So where nobody kicked or tackled and the ball ended clear of every player
    (no collision), it moved by its next logged velocity over BALL_DECAY, and every player by
    its own over PLAYER_DECAY: positions and velocities are read from the right columns."""
    cycles, ball = game["cycle"], game["ball"]
    assert list(cycles) == list(range(4590, 4611))
    assert sorted(game["players"]) == ["l11", "l7", "r1", "r2"]  # the parked numbers left out
    in_play = cycles[:-1] < 4608  # the goal at 4608 resets everything
    touched = np.isin(
        cycles[:-1],
        [
            cycle
            for player in commands.values()
            for cycle, (name, _) in player.items()
            if name in ("kick", "tackle", "catch")
        ],
    )

    def clear(name):
        """Steps a player (or the ball, None) ends clear of the ball and every other player:
        rcssserver collides two objects that overlap (sizes: task.PLAYER_SIZE, BALL_SIZE)."""
        rows = ball if name is None else game["players"][name]
        size = task.BALL_SIZE if name is None else task.PLAYER_SIZE
        others = [(ball, task.BALL_SIZE)] * (name is not None) + [
            (r, task.PLAYER_SIZE) for other, r in game["players"].items() if other != name
        ]
        return np.all(
            [
                np.linalg.norm(rows[1:, :2] - r[1:, :2], axis=1) > size + other_size + 0.1
                for r, other_size in others
            ],
            axis=0,
        )

    free = in_play & ~touched & clear(None)
    assert free.sum() >= 4
    moved = ball[1:, :2] - ball[:-1, :2]
    np.testing.assert_allclose(
        moved[free], ball[1:, 2:][free] / physics.BALL_DECAY, atol=2e-3, err_msg="ball"
    )
    for name, rows in game["players"].items():
        moving = in_play & clear(name)
        assert moving.sum() >= 10, name
        step = (rows[1:, :2] - rows[:-1, :2])[moving]
        np.testing.assert_allclose(
            step, rows[1:, 2:4][moving] / physics.PLAYER_DECAY, atol=2e-3, err_msg=name
        )


def test_the_server_received_the_last_command_the_agent_issued(commands):
    """The agent client's log and the server's command log, written by two programs, agree:
    each cycle the server got the last body command the agent's behaviours issued (with none,
    rcsc sends a turn of 0). With DRIBBLE, doPreprocess's full-power shot comes first and the
    action chain's kick or turn replaces it (why the surrogate's DRIBBLE never shoots)."""
    issued = game_log.read_agent_commands(DATA / "base_left-11.log.gz")
    received = commands[AGENT]
    assert set(issued) <= set(received) and len(issued) >= 15
    assert all(received[c] == ("turn", (0.0,)) for c in set(received) - set(issued))
    for cycle, sent in issued.items():
        name, values = received[cycle]
        assert sent[-1][0] == name, cycle
        if name != "turn":  # the client logs a turn's angle, the server gets its moment
            # ... and a dash's direction, which the client leaves out when it is 0
            logged = np.pad(values, (0, len(sent[-1][1]) - len(values)))
            np.testing.assert_allclose(sent[-1][1], logged, atol=0.01, err_msg=str(cycle))
    replaced = [sent for sent in issued.values() if len(sent) > 1]
    assert len(replaced) >= 5
    assert all(sent[0] == ("kick", (100.0, sent[0][1][1])) for sent in replaced)


def test_referee_messages_carry_hfo_statuses():
    messages = game_log.read_referee(DATA / "goal.rcl.gz")
    statuses = [(cycle, text) for cycle, text in messages if not text.startswith("IN_GAME")]
    assert statuses[0] == (4608, "GOAL-11")
    assert [cycle for cycle, _ in messages] == sorted(cycle for cycle, _ in messages)


def test_trial_ends_name_the_last_toucher():
    """The excerpt's goal, scored by the agent (GOAL-11: the last kick by number 11), ends
    with the agent as the last toucher."""
    assert game_log.trial_ends(DATA / "goal.rcl.gz") == [(4608, "GOAL", "L11")]


def test_an_untouched_trial_ends_with_no_toucher(tmp_path):
    path = tmp_path / "two.rcl"
    lines = [
        "10,0\t(referee IN_GAME-U-1)",
        "11,0\t(referee IN_GAME-R2)",
        "12,0\t(referee CAPTURED_BY_DEFENSE-2)",
        "13,0\t(referee IN_GAME-U-1)",
        "113,0\t(referee OUT_OF_TIME)",
    ]
    path.write_text("\n".join(lines) + "\n")
    assert game_log.trial_ends(path) == [
        (12, "CAPTURED_BY_DEFENSE", "R2"),
        (113, "OUT_OF_TIME", None),
    ]


def test_a_file_that_is_not_a_game_log_is_named(tmp_path):
    path = tmp_path / "notes.rcg"
    path.write_text("(playmode 1 play_on)\n")
    with pytest.raises(ValueError, match="notes.rcg: no show lines"):
        game_log.read_game(path)


def test_server_writes_game_logs_only_when_asked(tmp_path):
    needed = ("bin/HFO", "bin/rcssserver", "hfo/hfo.py", "hfo/libhfo_c.so")
    root = partial_root(tmp_path, *needed, "bin/teams/base/config/formations-dt/")
    server = launcher.Server(root, "base")
    quiet, logged = server.command(), server.command(tmp_path / "game")
    assert "--no-logging" in quiet and not any(c.startswith("--log-dir") for c in quiet)
    assert f"--log-dir={tmp_path / 'game'}" in logged and "--no-logging" not in logged


@pytest.mark.hfo
def test_a_logged_real_run_reads_back(hfo_root, tmp_path):
    """A real server with game logs on: its referee's statuses are the ones the agent saw,
    and the server received the last body command the agent issued, every cycle."""
    server = launcher.Server(hfo_root, "base", log_dir=tmp_path, game_logs=tmp_path / "game")
    statuses = []
    with server:
        env = HFOEnv.connect(server)
        try:
            while len(statuses) < 2:
                _, _, terminated, truncated, info = env.step(task.Action.SHORT_DRIBBLE)
                if terminated or truncated:
                    statuses.append(task.Status(info["status"]).name)
        finally:
            env.close()
    folder = server.game_log_dir
    assert folder.parent == tmp_path / "game"
    (rcg,), (rcl,) = folder.glob("*.rcg"), folder.glob("*.rcl")
    game = game_log.read_game(rcg)
    assert {"l7", "l11", "r1", "r2"} <= set(game["players"])
    referee = [text.split("-")[0] for _, text in game_log.read_referee(rcl)]
    assert [t for t in referee if t in task.Status.__members__ and t != "IN_GAME"][:2] == statuses
    assert [status for _, status, _ in game_log.trial_ends(rcl)][:2] == statuses
    (agent_log,) = folder.glob(f"{server.team_name}-*.log")
    issued = game_log.read_agent_commands(agent_log)
    unum = int(agent_log.stem.rsplit("-", 1)[1])
    received = game_log.read_commands(rcl)[(server.team_name, unum)]
    assert len(issued) > 20
    assert all(received[cycle][0] == sent[-1][0] for cycle, sent in issued.items())


def test_game_logs_may_change_on_resume_other_settings_may_not(tmp_path):
    """A run resumed with --game-logs (or without) continues; any other changed setting is
    refused before anything is written."""
    spec = {"teammate": "base", "episodes": 4, "seed": 0, "out": str(tmp_path / "run")}
    assert validate.open_run(spec, resume=False) == [0, 1, 2, 3]
    logged = {**spec, "game_logs": True, "episodes": 6}
    assert validate.open_run(logged, resume=True) == list(range(6))
    saved = (tmp_path / "run" / validate.RUN).read_text()
    with pytest.raises(validate.RunError, match="seed"):
        validate.open_run({**logged, "seed": 1}, resume=True)
    assert (tmp_path / "run" / validate.RUN).read_text() == saved
