"""The shot check (`controllers.best_shot`) against a plain-loop port of agent2d's: whether a
defender reaches a shot before it crosses the goal line (ShootGenerator::createShoot,
maybeGoalieCatch and opponentCanReach, FieldAnalyzer::predict_player_turn_cycle, rcsc's
dash distance table), on the same nine courses at the last two speeds of agent2d's ladder;
and on shots near the goal, against agent2d's whole search (25 courses, its whole ladder)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from agent2d_port import (
    BALL_DECAY,
    BALL_SPEED,
    CATCHABLE_AREA,
    KICKABLE_AREA,
    PLAYER_DECAY,
    cycles_to_reach,
    turns,
)

from otlpp_jax import task
from surrogate import actions, controllers, defense, physics

# A still ball, a kicker whose kick adds up to 2 m/cycle, and two of the ladder's speeds.
STILL_BALL = np.zeros(2)
KICK_ACCEL = 2.0
SPEEDS = (2.7, 3.0)


def _reaches(ball, velocity, reach_step, pos, vel, body, goalie):
    """maybeGoalieCatch / opponentCanReach, for opponents seen this cycle (pos count 0):
    (reaches the course, may reach it: its dashes in time and its steps one late at most,
    the goalie's only inside its penalty area)."""
    may_reach = False
    for cycle in range(1, reach_step):
        travel = (1.0 - BALL_DECAY**cycle) / (1.0 - BALL_DECAY)
        point = ball + velocity * travel
        inertia = pos + vel * (1.0 - PLAYER_DECAY**cycle) / (1.0 - PLAYER_DECAY)
        distance = float(np.linalg.norm(point - inertia))
        in_area = point[0] >= 36.0 and abs(point[1]) <= 20.16
        control = CATCHABLE_AREA if goalie and in_area else KICKABLE_AREA
        if goalie and in_area:
            distance -= 0.02 * float(np.linalg.norm(pos - ball))  # seen_dist_noise
        if distance - control - (0.15 if goalie else 0.0) < 0.001:
            return True, True
        dash = distance
        if cycle > 1:
            dash = (dash - control * 0.9) * 0.999 if goalie else dash - control * 0.8
        dashes = cycles_to_reach(dash)
        if dashes > cycle:
            continue
        angle = math.atan2(*(point - inertia)[::-1])
        speed = float(np.linalg.norm(vel))
        n_turn = turns(body, speed, angle, distance, control + (0.1 if goalie else 0.0))
        steps = dashes + n_turn + (1 if n_turn else 0)
        # The goalie reaches on time inside its penalty area; anyone else a cycle early.
        early = 0 if goalie and in_area else 1
        if steps <= cycle - early:
            return True, True
        may_reach |= steps <= cycle + 1 and (in_area or not goalie)
    return False, may_reach


def _course(ball, target, speed, pos, vel, body):
    """createShoot for one course at one first speed: (safe, the goalie never reaches it,
    the defender never does)."""
    offset = target - ball
    distance = float(np.linalg.norm(offset))
    velocity = offset / distance * speed
    reach_step = math.ceil(math.log(1 - distance * (1 - BALL_DECAY) / speed, BALL_DECAY))
    blocked, never = False, [True, True]
    for i in range(2):
        to_opponent = pos[i] - ball
        if pos[i][0] < 6.0 or abs(pos[i][1]) > 20.16 or to_opponent @ offset <= 0.0:
            continue
        reaches, may_reach = _reaches(ball, velocity, reach_step, pos[i], vel[i], body[i], i == 0)
        blocked |= reaches
        never[i] = not may_reach
    return (not blocked, *never)


def one_kick_speed(direction, ball_vel, kick_accel):
    """KickTable::calc_max_velocity by brute force: the fastest speed along `direction`, up
    to full, that one kick of `kick_accel` gives a ball moving at `ball_vel` (0 if none)."""
    speeds = np.linspace(0.0, BALL_SPEED, 30001)
    reached = np.linalg.norm(speeds[:, None] * direction - ball_vel, axis=1) <= kick_accel
    return float(speeds[reached].max()) if reached.any() else 0.0


def agent2d_speeds(distance, one_kick):
    """ShootGenerator::createShoot's ladder of first speeds, as its loop runs: from (distance
    + 5) x (1 - ball decay), the one-kick speed or 1.5, up by 0.3, the last at full speed."""
    speeds = []
    speed = max((distance + 5.0) * (1.0 - BALL_DECAY), one_kick, 1.5)
    while True:
        if speed > BALL_SPEED - 0.001:
            return [*speeds, BALL_SPEED]
        speeds.append(speed)
        speed += 0.3


def agent2d_courses(ball, ball_vel, kick_accel, targets, pos, vel, body, whole_ladder=False):
    """Each target at the last two speeds of its ladder (all of it with `whole_ladder`), by
    target then speed (SEARCH_UNTIL_MAX_SPEED_AT_SAME_POINT): rows of (target y, speed, safe:
    neither the goalie (opponent 0) nor the defender reaches it (createShoot), the goalie
    never reaches it, the defender never does, listed: no slower safe course of the target
    was one neither may reach, one kick reaches its speed)."""
    rows = []
    for target in targets:
        offset = target - ball
        distance = float(np.linalg.norm(offset))
        one_kick = one_kick_speed(offset / distance, ball_vel, kick_accel)
        ladder = agent2d_speeds(distance, one_kick)
        speeds = ladder if whole_ladder else ([BALL_SPEED] + ladder)[-2:]
        listed = True
        for speed in speeds:
            safe, goalie_never, defender_never = _course(ball, target, speed, pos, vel, body)
            one = speed <= one_kick + 0.001
            rows.append((target[1], speed, safe, goalie_never, defender_never, listed, one))
            listed &= not (safe and goalie_never and defender_never)
    return np.array(rows)


def agent2d_search_finds_a_shot(ball, ball_vel, kick_accel, pos, vel, body):
    """ShootGenerator::generate's whole search: 25 courses between the inset posts, each at
    every speed of its ladder."""
    rows = agent2d_courses(
        ball, ball_vel, kick_accel, _targets(ball, 25), pos, vel, body, whole_ladder=True
    )
    return bool(rows[:, 2].any())


def agent2d_safe_courses(ball, ball_vel, kick_accel, targets, pos, vel, body):
    """Which courses (by target, then speed) neither the goalie (opponent 0) nor the
    defender reaches (createShoot)."""
    return agent2d_courses(ball, ball_vel, kick_accel, targets, pos, vel, body)[:, 2].astype(bool)


def agent2d_score(ball, target, goalie, goalie_never, defender_never, one_kick):
    """ShootGenerator::evaluateCourses for one course."""
    score = 1.0 + 50.0 * one_kick + 100.0 * goalie_never + 100.0 * defender_never
    angle = math.degrees(
        abs(
            math.remainder(
                math.atan2(*(target - ball)[::-1]) - math.atan2(*(goalie - ball)[::-1]), 2 * math.pi
            )
        )
    )
    variance = 1.0 if goalie_never else 100.0
    score *= 1.0 - math.exp(-(angle**2) / (2.0 * variance))
    if float(np.linalg.norm(target - ball)) > 8.0:
        y_distance = max(0.0, abs(float(target[1])) - 4.0)
        score *= math.exp(-(y_distance**2) / (2.0 * (task.GOAL_HALF_WIDTH - 1.5) ** 2))
    return score


@pytest.mark.parametrize(
    "distance, one_kick",
    [(5.0, 0.0), (20.0, 1.0), (43.0, 2.0), (12.0, 2.45), (12.0, 2.65), (30.0, 2.999), (9.0, 3.0)],
)
def test_shot_speeds_are_the_last_two_of_agent2d_ladder(distance, one_kick):
    """Against createShoot's loop run as it runs (`agent2d_speeds`), at the ladder's edges
    too: a start a step, a hair and nothing below full speed."""
    want = ([BALL_SPEED] + agent2d_speeds(distance, one_kick))[-2:]
    got = controllers.shot_speeds(jnp.float32(distance), jnp.float32(one_kick))
    np.testing.assert_allclose(got, want, atol=1e-5)


def _situations(count, seed=0):
    """(ball, ball velocity, kicker's acceleration, the defenders' pos, vel, body): the ball
    still in half the situations, rolling up to 1 m/cycle in the others."""
    rng = np.random.default_rng(seed)
    ball = np.stack([rng.uniform(25.0, 48.0, count), rng.uniform(-15.0, 15.0, count)], -1)
    ball_vel = rng.uniform(-1.0, 1.0, (count, 2)) * (rng.random((count, 1)) < 0.5)
    kick_accel = rng.uniform(1.0, physics.BALL_ACCEL_MAX, count)
    goalie = np.stack([rng.uniform(46.0, 52.0, count), rng.uniform(-7.0, 7.0, count)], -1)
    defender = ball + rng.uniform(-6.0, 6.0, (count, 2))
    pos = np.stack([goalie, defender], 1)
    vel = rng.uniform(-0.4, 0.4, (count, 2, 2))
    body = rng.uniform(-np.pi, np.pi, (count, 2))
    return ball, ball_vel, kick_accel, pos, vel, body


def _best_shots(situations):
    """`controllers.best_shot` over a batch of `_situations`."""
    return jax.jit(jax.vmap(controllers.best_shot, in_axes=(0, 0, 0, 0, 0, 0, None)))(
        *map(jnp.asarray, situations), defense.REACH_RADII
    )


def _targets(ball, count=9):
    """ShootGenerator's courses for a ball: `count` targets on the goal line between the
    posts, each post inset by 0.6 m + 4.2% of its distance from the ball (at most 1.5 m)."""

    def inset(post_y):
        post = np.array([task.PITCH_HALF_LENGTH, post_y])
        return min(1.5, 0.6 + 0.042 * float(np.linalg.norm(post - ball)))

    low = -task.GOAL_HALF_WIDTH + inset(-task.GOAL_HALF_WIDTH)
    high = task.GOAL_HALF_WIDTH - inset(task.GOAL_HALF_WIDTH)
    ys = np.linspace(low, high, count)
    return np.stack([np.full(count, task.PITCH_HALF_LENGTH), ys], -1)


def test_a_shot_is_safe_where_agent2d_finds_a_course_no_defender_reaches():
    situations = _situations(300)
    ball = situations[0]
    targets, speeds, margins = _best_shots(situations)
    agree, chosen_safe, safe_count = 0, 0, 0
    for i in range(len(ball)):
        ball_i, ball_vel, accel, pos, vel, body = (x[i] for x in situations)
        rows = agent2d_courses(ball_i, ball_vel, accel, _targets(ball_i), pos, vel, body)
        safe = rows[:, 2].astype(bool)
        agree += bool(margins[i] > 0) == bool(safe.any())
        if margins[i] > 0:
            safe_count += 1
            chosen = int(
                np.argmin(
                    np.abs(rows[:, 0] - float(targets[i, 1]))
                    + np.abs(rows[:, 1] - float(speeds[i]))
                )
            )
            chosen_safe += bool(safe[chosen])
    # Both kinds of situation occur, and the two checks agree on nearly all of them (the
    # surrogate counts dashes as a continuous time and gives the goalie its catch area
    # everywhere).
    assert 0.2 < np.mean(margins > 0) < 0.9
    assert agree / len(ball) >= 0.95
    assert chosen_safe / safe_count >= 0.95


def test_course_scores_are_agent2d_evaluate_courses():
    """`course_scores` against the plain formula, course by course, for every kind of course
    (the goalie, the defender, both or neither never reaching it; one kick reaching it or
    not)."""
    rng = np.random.default_rng(5)
    for _ in range(40):
        ball = np.array([rng.uniform(30.0, 50.0), rng.uniform(-15.0, 15.0)])
        goalie = np.array([rng.uniform(47.0, 52.5), rng.uniform(-6.0, 6.0)])
        targets = _targets(ball)
        never = rng.random((9, 2)) < 0.5
        one_kick = rng.random(9) < 0.5
        scores = controllers.course_scores(
            *map(jnp.asarray, (ball, targets, goalie, never, one_kick))
        )
        expected = [
            agent2d_score(ball, t, goalie, *n, o)
            for t, n, o in zip(targets, never, one_kick, strict=True)
        ]
        np.testing.assert_allclose(scores, expected, rtol=1e-4, atol=1e-4)


def test_the_shot_goes_for_the_safe_course_agent2d_scores_highest():
    """Where agent2d finds a safe course, the surrogate's shot (`best_shot`) goes for the one
    evaluateCourses scores highest of those it lists (agent2d's own checks decide which never
    reach it; every safe speed up to one neither defender may reach), not only for the one
    with the most steps to spare."""
    situations = _situations(300, seed=1)
    targets, speeds, _ = _best_shots(situations)
    agree, counted = 0, 0
    for i in range(len(situations[0])):
        ball, ball_vel, accel, pos, vel, body = (x[i] for x in situations)
        rows = agent2d_courses(ball, ball_vel, accel, _targets(ball), pos, vel, body)
        if not rows[:, 2].any():
            continue
        scores = [
            agent2d_score(ball, np.array([task.PITCH_HALF_LENGTH, y]), pos[0], g, d, one)
            if safe and listed
            else -np.inf
            for y, _, safe, g, d, listed, one in rows
        ]
        counted += 1
        best = int(np.argmax(scores))
        agree += (abs(float(targets[i, 1]) - rows[best, 0]) < 1e-3) & (
            abs(float(speeds[i]) - rows[best, 1]) < 1e-3
        )
    assert counted >= 60
    assert agree / counted >= 0.9


@pytest.mark.parametrize(
    "ball, goalie, goalie_body, defender",
    [
        # A real HFO scene (base x noop, 2026-12-24): the teammate at the byline 13.7 m out,
        # the goalie at its near post facing the field; agent2d dribbled on.
        ((50.4, 13.4), (51.2, 6.4), -170.0, (46.6, -0.4)),
        # The goalie 2 m from a ball 8.6 m out: the course past its side is 0.2 m inside its
        # catchable area less the 2% noise (safe with the catch area and no noise).
        ((47.1, -7.0), (49.1, -7.0), 180.0, (46.6, -0.4)),
        # A real HFO scene (base x scripted, 2026-12-24): the teammate 17 m out in the middle,
        # the goalie on its line facing along it; agent2d dribbled on. The far-post course
        # passes 4.9 m from the goalie once the noise is taken off: within 5 m it back-dashes
        # instead of turning, and catches (safe when the noise is taken off the catch only).
        ((35.6, 1.78), (50.1, 0.7), 92.0, (32.4, 7.9)),
    ],
)
def test_each_course_is_safe_where_agent2d_finds_it_safe_near_the_goalie(
    ball, goalie, goalie_body, defender
):
    """maybeGoalieCatch inside the penalty area: the catchable area, and the goalie's distance
    less 2% of its distance from the shooter (seen_dist_noise) in its dashes, turns and
    catch, course by course."""
    ball = np.array(ball)
    pos = np.array([goalie, defender])
    vel, body = np.zeros((2, 2)), np.radians([goalie_body, 180.0])
    _, _, margins, _ = controllers.shot_courses(
        *map(jnp.asarray, (ball, STILL_BALL, KICK_ACCEL, pos, vel, body)), defense.REACH_RADII
    )
    safe = agent2d_safe_courses(ball, STILL_BALL, KICK_ACCEL, _targets(ball), pos, vel, body)
    np.testing.assert_array_equal(np.asarray(margins) > 0, safe)


def test_the_margin_counts_a_turn_for_a_goalie_facing_away_from_the_course():
    ball = jnp.array([40.0, 10.0])
    pos = jnp.array([[50.0, 4.0], [5.0, 30.0]])  # the defender is out of the picture
    facing_ball = jnp.arctan2(10.0 - 4.0, 40.0 - 50.0)
    facing_far_post = -jnp.pi / 2  # along the goal line, where the best course crosses it
    still = jnp.zeros((2, 2))
    *_, turning = controllers.best_shot(
        ball, STILL_BALL, KICK_ACCEL, pos, still, jnp.array([facing_ball, 0.0]), defense.REACH_RADII
    )
    *_, ready = controllers.best_shot(
        ball,
        STILL_BALL,
        KICK_ACCEL,
        pos,
        still,
        jnp.array([facing_far_post, 0.0]),
        defense.REACH_RADII,
    )
    # Its turn leaves a safe course; facing along the line, none.
    assert float(turning) > 0.0 > float(ready)


def test_the_first_safe_course_is_the_lowest_one_with_a_positive_margin():
    """`first_safe_course` against a plain loop over the courses (lowest y first)."""
    rng = np.random.default_rng(3)
    targets = jnp.asarray(_targets(np.array([40.0, 0.0])))
    speeds = jnp.asarray(rng.choice(SPEEDS, 9))
    for margins in rng.choice(
        [-2.0, -1.0, 0.0, 1.0, 2.0], size=(200, 9), p=[0.3, 0.2, 0.2, 0.2, 0.1]
    ):
        target, speed, any_safe = controllers.first_safe_course(
            targets, speeds, jnp.asarray(margins)
        )
        safe = [i for i in range(9) if margins[i] > 0]
        assert bool(any_safe) == bool(safe)
        if safe:
            np.testing.assert_allclose(target, targets[safe[0]])
            assert float(speed) == float(speeds[safe[0]])


A = task.Action
# The agent with the ball 12.5 m from goal: every course unsafe (goalie and defender just
# ahead), or (the goalie on its line below the middle, the defender away) the lowest course
# and those from y = 0 up safe: the first safe is the lowest, the best the one above the
# middle (neither defender ever reaches it, within 4 m of the goal's centre), the one with
# the most steps to spare the highest.
AGENT_AT, BALL_AT = (39.4, 0.0), (40.0, 0.0)
BLOCKED = (AGENT_AT, (5.0, 30.0), (42.5, 0.0), (41.5, 1.5))
GAP = (AGENT_AT, (5.0, 30.0), (49.0, -2.0), (5.0, -30.0))
FACING_BALL = (0.0, 0.0, math.pi, math.pi)


def _courses(positions):
    return controllers.shot_courses(
        jnp.asarray(BALL_AT),
        jnp.asarray(STILL_BALL),
        KICK_ACCEL,
        jnp.asarray(positions[2:]),
        jnp.zeros((2, 2)),
        jnp.asarray(FACING_BALL[2:]),
        defense.REACH_RADII,
    )


def _state(sim, positions, memory):
    return sim.make_state(BALL_AT, pos=positions, body=FACING_BALL, shot_memory=memory)


def test_shoot_with_no_safe_course_kicks_for_the_remembered_course(sim):
    """HFO's SHOOT with no safe course reads a stale course (Agent::doSmartKick), and a
    search that finds none leaves the memory as it was."""
    for memory in ((52.5, -5.0, 2.7), (52.5, 5.0, 3.0)):
        target, after = actions.shoot_target(
            A.SHOOT, _state(sim, BLOCKED, memory), _courses(BLOCKED)
        )
        np.testing.assert_allclose(target, memory)
        np.testing.assert_allclose(after, memory)


def test_a_search_with_a_safe_course_shoots_the_best_and_remembers_the_first(sim):
    courses = _courses(GAP)
    targets, speeds, margins, scores = courses
    first = int(np.argmax(np.asarray(margins) > 0))
    best = int(np.argmax(np.where(np.asarray(margins) > 0, scores, -np.inf)))
    safest = int(np.argmax(margins))
    assert len({first, best, safest}) == 3  # the three courses differ here
    state = _state(sim, GAP, (52.5, -5.0, 3.0))
    course, memory = actions.shoot_target(A.SHOOT, state, courses)
    np.testing.assert_allclose(course, (*targets[best], speeds[best]))
    np.testing.assert_allclose(memory, (*targets[first], speeds[first]))
    # The env keeps it: one SHOOT cycle later the state remembers the first safe course.
    after = sim.run_step([state], [A.SHOOT])[1]
    np.testing.assert_allclose(after.shot_memory[0], (*targets[first], speeds[first]), atol=1e-5)


def test_the_env_shoots_for_the_remembered_course(sim):
    """With no safe course the ball leaves on the remembered course's side: the same
    episodes (same keys) differ only in the memory; three SHOOTs (the smart kick's kicks)."""
    states = [_state(sim, BLOCKED, m) for m in ((52.5, -5.0, 3.0), (52.5, 5.0, 3.0))]
    for step in range(3):
        keys = jnp.stack([jax.random.key(step)] * 2)
        after = sim.run_step(states, [A.SHOOT] * 2, keys=keys)[1]
        states = [jax.tree.map(lambda x, i=i: jnp.asarray(x[i]), after) for i in range(2)]
    assert after.ball_vel[0, 1] < after.ball_vel[1, 1] - 0.2


def test_shoot_kicks_at_its_courses_speed(sim):
    """SHOOT asks its kick for the course's first speed: a ball already rolling toward the
    goal takes one kick, to each speed as the course says."""
    state = _state(sim, BLOCKED, (52.5, -5.0, 3.0)).replace(ball_vel=jnp.array([1.5, 0.0]))
    points, cycles = controllers.intercepts(state.pos, state.ball_pos, state.ball_vel)
    speeds = []
    for speed in SPEEDS:
        course = jnp.array([52.5, -5.0, speed])
        kick = actions.agent_command(A.SHOOT, state, points, cycles, course, actions.ActionParams())
        speeds.append(float(physics.norm(kick[2])))
    np.testing.assert_allclose(speeds, SPEEDS, rtol=1e-4)


def test_the_shot_memory_lasts_across_trials(sim):
    """The agent's process outlives a trial, and so does its stale course."""
    ending = sim.make_state(BALL_AT, cycle=sim.style_params("agent2d").max_cycles - 1)
    ending = ending.replace(shot_memory=jnp.asarray((52.5, -5.0, 2.7)))
    after = sim.run_step([ending], [A.NOOP])[1]
    assert int(after.cycle[0]) == 0  # the trial ended and a new one began
    np.testing.assert_allclose(after.shot_memory[0], (52.5, -5.0, 2.7))


def _near_goal_situations(count, seed):
    """The ball 2-9 m from the goal line and 8-16 m wide, the goalie by its near post, the
    defender anywhere near: where real agent2d teammates shoot past the goalie from tight
    angles (base x noop, 2026-12-24: 69 shots from x > 44, 58% goals)."""
    rng = np.random.default_rng(seed)
    side = rng.choice([-1.0, 1.0], count)
    ball = np.stack([rng.uniform(43.5, 50.5, count), side * rng.uniform(8.0, 16.0, count)], -1)
    goalie = np.stack([rng.uniform(50.0, 51.6, count), side * rng.uniform(5.5, 7.2, count)], -1)
    defender = np.stack([rng.uniform(40.0, 50.0, count), rng.uniform(-10.0, 10.0, count)], -1)
    pos = np.stack([goalie, defender], 1)
    vel = rng.uniform(-0.1, 0.1, (count, 2, 2))
    body = rng.uniform(-np.pi, np.pi, (count, 2))
    kick_accel = rng.uniform(1.0, physics.BALL_ACCEL_MAX, count)
    return ball, np.zeros((count, 2)), kick_accel, pos, vel, body


def test_near_the_goal_a_shot_is_safe_where_agent2d_whole_search_finds_one():
    """Past a goalie at its near post a course is safe only between the ball's ticks: at
    the posts' own insets, and often only a little below full speed. The surrogate's nine
    courses at the ladder's last two speeds find a shot where agent2d's 25 courses at all its
    speeds do."""
    situations = _near_goal_situations(200, seed=4)
    *_, margins = _best_shots(situations)
    found = np.array(
        [
            agent2d_search_finds_a_shot(*(x[i] for x in situations))
            for i in range(len(situations[0]))
        ]
    )
    assert 0.2 < found.mean() < 0.9
    assert np.mean((np.asarray(margins) > 0) == found) >= 0.93
