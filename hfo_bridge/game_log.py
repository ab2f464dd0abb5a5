"""Real HFO's own logs, cycle by cycle: what the surrogate's fit cannot see in features.

A server started with `game_logs` (`otlpp validate --game-logs`, `otlpp calibrate
--game-logs`) has rcssserver write its game log (`*.rcg`: every object's position and
velocity each cycle) and command log (`*.rcl`: each player's commands and the referee's
messages, HFO's statuses among them), and HFO's agent client its own log
(`<team>-<unum>.log`: each body command as the agent's behaviours issued it, several a cycle
when a later one replaced an earlier). Each reader takes a path, gzipped or not.
"""

import gzip
import re
from pathlib import Path

import numpy as np

from otlpp_jax import task

_NUMBER = r"(-?[\d.]+(?:e-?\d+)?)"
_SHOW = re.compile(r"\(show (\d+) ")
_BALL = re.compile(r"\(\(b\) " + " ".join([_NUMBER] * 4) + r"\)")
# ((side unum) type state x y vx vy body neck ...
_PLAYER = re.compile(r"\(\(([lr]) (\d+)\) \d+ (\S+) " + " ".join([_NUMBER] * 5))
_RECEIVED = re.compile(r"^(\d+),\d+\tRecv (\S+)_(\d+): (.*)$")
_REFEREE = re.compile(r"^(\d+),\d+\t\(referee (\S+)\)")
_AGENT_COMMAND = re.compile(r"^(\d+) \d+ M \S*player_agent\.cpp: (\w+)\(([^)]*)\)")
BODY_COMMANDS = ("kick", "dash", "turn", "tackle", "catch", "move")


def _lines(path):
    path = Path(path)
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rt", errors="replace") as lines:
        yield from lines


def read_game(path):
    """The game log's show lines as arrays: `cycle` (T,), `ball` (T, 4: x, y, vx, vy) and
    `players` {"l7": (T, 5: x, y, vx, vy, body in degrees)} for every player that is on the
    pitch in some show line (HFO parks the unused numbers off it, state 0). rcssserver's
    frame: the left team attacks +x, as the agent does."""
    cycles, balls, players, active = [], [], {}, set()
    for line in _lines(path):
        show = _SHOW.match(line)
        if not show:
            continue
        ball = _BALL.search(line)
        if ball is None:
            raise ValueError(f"{path}: show line of cycle {show.group(1)} has no ball")
        for side, unum, state, *values in _PLAYER.findall(line):
            name = f"{side}{unum}"
            players.setdefault(name, []).append([float(v) for v in values])
            if int(state, 16) != 0:
                active.add(name)
        cycles.append(int(show.group(1)))
        balls.append([float(v) for v in ball.groups()])
    if not cycles:
        raise ValueError(f"{path}: no show lines (is it an rcssserver game log, .rcg?)")
    return {
        "cycle": np.asarray(cycles),
        "ball": np.asarray(balls),
        "players": {name: np.asarray(players[name]) for name in sorted(active)},
    }


def read_commands(path):
    """The command log's body commands: {(team, unum): {cycle: (command, arguments)}}, the
    one command of each kind rcssserver received from a player in a cycle (kick, dash, turn,
    tackle, catch, move; neck, view and say commands left out)."""
    commands = {}
    for line in _lines(path):
        received = _RECEIVED.match(line)
        if not received:
            continue
        cycle, team, unum, text = received.groups()
        for name, arguments in re.findall(r"\((\w+)([^()]*)\)", text):
            if name in BODY_COMMANDS:
                values = tuple(float(v) for v in re.findall(_NUMBER, arguments))
                commands.setdefault((team, int(unum)), {})[int(cycle)] = (name, values)
    return commands


def read_referee(path):
    """The command log's referee messages in order: [(cycle, message)], HFO's statuses
    among them (`GOAL-11`: a goal, the last kick by number 11; `CAPTURED_BY_DEFENSE-1`)."""
    return [
        (int(m.group(1)), m.group(2)) for m in map(_REFEREE.match, _lines(path)) if m is not None
    ]


TRIAL_ENDS = tuple(
    s.name for s in task.Status if s not in (task.Status.IN_GAME, task.Status.SERVER_DOWN)
)


def trial_ends(path):
    """Each trial's end in a command log: [(cycle, status, last toucher)]. HFO's referee tags
    every in-trial cycle with who touched the ball last (`IN_GAME-L7`: left number 7;
    `IN_GAME-U-1`: no one yet), so the toucher is "L7" or "R2", or None for an untouched
    trial. Where real trials end and whose touch ended them is what the outcome fractions
    alone cannot show (a pass over the halfway line against a dribble out of bounds)."""
    ends, toucher = [], None
    for cycle, message in read_referee(path):
        status, _, tag = message.partition("-")
        if status == "IN_GAME":
            toucher = None if tag.startswith("U") else tag
        elif status in TRIAL_ENDS:
            ends.append((cycle, status, toucher))
            toucher = None
    return ends


def read_agent_commands(path):
    """HFO's agent client log: {cycle: [(command, arguments)]}, every body command its
    behaviours issued in the order issued. rcsc's ActionEffector sends only the last: a
    DRIBBLE's doPreprocess may kick for a shot, then the action chain's kick replaces it."""
    issued = {}
    for line in _lines(path):
        command = _AGENT_COMMAND.match(line)
        if command:
            cycle, name, arguments = command.groups()
            values = tuple(float(v) for v in re.findall(_NUMBER, arguments))
            issued.setdefault(int(cycle), []).append((name.lower(), values))
    return issued
