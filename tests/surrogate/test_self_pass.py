"""agent2d's SelfPass (`controllers.self_pass_courses`): the vectorised courses against a plain
loop over SelfPassGenerator's createCourses, canKick and checkOpponent, and the teammate that
kicks one into open field and runs all the way onto it."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from otlpp_jax import task
from surrogate import controllers, physics, rules, styles, teammate
from surrogate.features import TEAMMATE

# (dribbler pos, vel, body), ball (pos, vel), opponents (goalie, defender) (pos, vel, body).
CASES = {
    "open field": (
        ((15.0, 5.0), (0.1, 0.0), 0.3),
        ((15.6, 5.1), (0.0, 0.0)),
        (((50.0, 0.0), (0.0, 0.0), math.pi), ((30.0, -10.0), (0.0, 0.0), 2.5)),
    ),
    "defender ahead, moving": (
        ((25.0, -8.0), (0.3, 0.2), -0.4),
        ((25.5, -8.3), (0.1, -0.1)),
        (((48.0, -2.0), (-0.1, 0.0), math.pi), ((31.0, -7.0), (-0.3, 0.1), 2.8)),
    ),
    "near the goal": (
        ((40.0, 12.0), (0.0, -0.2), -1.2),
        ((40.3, 11.4), (0.0, 0.0)),
        (((51.0, 1.0), (0.0, 0.0), math.pi), ((44.0, 6.0), (0.0, 0.0), 2.0)),
    ),
}


def _reference_courses(dribbler, ball, opponents):
    """SelfPassGenerator, one course at a time: {(direction, dashes): (receive, safe)}, over
    `controllers.self_pass_courses`'s directions (the body's, then every 6 degrees within 84 of
    the x axis) and dash counts."""
    (pos, vel, body), (ball_pos, ball_vel) = dribbler, ball
    pos, vel, ball_pos, ball_vel = map(np.asarray, (pos, vel, ball_pos, ball_vel))
    speed = float(np.hypot(*vel))
    max_turn = math.pi / (1.0 + 5.0 * speed * physics.PLAYER_DECAY)
    max_dash = (
        6
        if ball_pos[0] < -20
        else 7
        if ball_pos[0] < 0
        else 13
        if ball_pos[0] < 10
        else 15
        if ball_pos[0] < 20
        else 20
    )
    courses = {}
    headings = [body] + [math.radians(d) for d in range(-84, 85, 6)]
    for a, angle in enumerate(headings):
        turns = 0 if a == 0 else 1
        off_body = abs(math.remainder(angle - body, 2 * math.pi))
        allowed = off_body <= max_turn and not (
            ball_pos[0] < 52.5 - 16.5 + 5.0
            and abs(math.remainder(angle, 2 * math.pi)) > math.radians(85.0)
        )
        accel = 0.6 * np.array([math.cos(angle), math.sin(angle)])
        me, v = pos + vel, vel * physics.PLAYER_DECAY
        cache, stopped = [], False
        for step in range(1, 22):
            if step > turns:
                v = v + accel
                if np.hypot(*v) > physics.PLAYER_SPEED_MAX:
                    v = v / np.hypot(*v) * physics.PLAYER_SPEED_MAX
            me = me + v
            if step > turns and (
                me[0] > 50.0 or (abs(me[1]) > 31.0 and me[1] * math.sin(angle) > 0.0)
            ):
                stopped = True
            cache.append((me.copy(), stopped))
            v = v * physics.PLAYER_DECAY
        for j, dashes in enumerate((5, 6, 7, 8, 9, 10, 12, 14, 16, 18, 20)):
            receive, broken = cache[turns + dashes - 1]
            steps = 1 + turns + dashes
            first_speed = np.hypot(*(receive - ball_pos)) * 0.06 / (1.0 - 0.94**steps)
            first_vel = (receive - ball_pos) / np.hypot(*(receive - ball_pos)) * first_speed
            ball_next = ball_pos + first_vel
            kick_accel = physics.kick_accel(
                jnp.asarray(pos), jnp.float32(body), jnp.asarray(ball_pos)
            )
            safe = (
                allowed
                and not broken
                and dashes <= max_dash
                and np.hypot(*(first_vel - ball_vel)) <= float(kick_accel)
                and first_speed <= physics.BALL_SPEED_MAX
                and np.hypot(*(ball_next - pos - vel)) >= task.PLAYER_SIZE + task.BALL_SIZE + 0.1
            )
            direction = (receive - ball_pos) / np.hypot(*(receive - ball_pos))
            for goalie, (opos, ovel, obody) in zip((True, False), opponents, strict=True):
                opos, ovel = np.asarray(opos), np.asarray(ovel)
                control_next = (
                    rules.GOALIE_CATCH_AREA
                    if goalie and bool(rules.in_penalty_area(jnp.asarray(ball_next)))
                    else task.KICKABLE_AREA
                )
                onext = opos + ovel
                odashed = onext + 0.6 * np.array([math.cos(obody), math.sin(obody)])
                if np.hypot(*(ball_next - onext)) < control_next + 0.1:
                    safe = False
                if np.hypot(*(ball_next - odashed)) < control_next:
                    safe = False
                ahead = float(np.dot(opos - ball_pos, direction))
                if ahead < -4.0:
                    continue
                control = (
                    rules.GOALIE_CATCH_AREA
                    if goalie and bool(rules.in_penalty_area(jnp.asarray(receive)))
                    else task.KICKABLE_AREA
                )
                inertia = opos + ovel * (1.0 - physics.PLAYER_DECAY**steps) / (
                    1.0 - physics.PLAYER_DECAY
                )
                target_dist = float(np.hypot(*(receive - inertia)))
                if target_dist > controllers.REAL_SPEED_MAX * steps + control:
                    continue
                dash_dist = target_dist - control - 0.2 - 0.01 * float(np.hypot(*(opos - pos)))
                opp_turns = float(
                    controllers.turn_steps(
                        jnp.asarray(receive - inertia),
                        jnp.float32(obody),
                        jnp.float32(control),
                        jnp.float32(np.hypot(*ovel)),
                        back_dash=False,
                    )
                )
                opp_steps = float(controllers.dash_steps(jnp.float32(max(dash_dist, 0.0))))
                opp_steps += opp_turns + (opp_turns > 0)
                bonus = (1.0 + (receive[0] < 27.0)) if ahead > 0.8 else 0.0
                if target_dist - control < 0.001 or opp_steps - bonus <= steps:
                    safe = False
            courses[a, j] = (receive, safe)
    return courses


def _jnp_case(case):
    (pos, vel, body), (ball_pos, ball_vel), opponents = case
    dribbler = (jnp.asarray(pos), jnp.asarray(vel), jnp.float32(body))
    defence = tuple(jnp.asarray([o[i] for o in opponents], jnp.float32) for i in range(3))
    return dribbler, jnp.asarray(ball_pos), jnp.asarray(ball_vel), defence


@pytest.mark.parametrize("name", CASES)
def test_self_pass_courses_match_a_plain_loop_over_agent2d_s_generator(name):
    dribbler, ball_pos, ball_vel, defence = _jnp_case(CASES[name])
    receive, first_vel, steps, safe = map(
        np.asarray, controllers.self_pass_courses(dribbler, ball_pos, ball_vel, defence)
    )
    reference = _reference_courses(CASES[name][0], CASES[name][1], CASES[name][2])
    expected_receive = np.array([[reference[a, j][0] for j in range(11)] for a in range(30)])
    expected_safe = np.array([[reference[a, j][1] for j in range(11)] for a in range(30)])
    np.testing.assert_allclose(receive, expected_receive, atol=1e-3)
    np.testing.assert_allclose(
        first_vel * physics.travel(steps)[..., None], receive - np.asarray(ball_pos), atol=1e-3
    )
    # Float32 against float64: one course on a threshold's edge may differ (0 do in these
    # cases; a reach 0.2 m too long, or the bonus to x 30, changes 1-3 of the 330).
    assert np.sum(safe != expected_safe) <= 1
    assert expected_safe.sum() > 0


def test_a_defender_on_the_line_closes_the_self_passes_past_it():
    """The open field's long self passes along the body (0.3 rad), gone with a defender
    standing 7 m down that line."""
    dribbler, ball_pos, ball_vel, defence = _jnp_case(CASES["open field"])
    positions, velocities, bodies = defence
    on_the_line = (
        positions.at[1].set(jnp.array([22.0, 7.0])),
        velocities.at[1].set(0.0),
        bodies.at[1].set(math.pi),
    )
    receive, _, _, open_safe = controllers.self_pass_courses(dribbler, ball_pos, ball_vel, defence)
    _, _, _, closed_safe = controllers.self_pass_courses(dribbler, ball_pos, ball_vel, on_the_line)
    offsets = np.asarray(receive) - np.asarray(ball_pos)
    along = np.abs(np.arctan2(offsets[..., 1], offsets[..., 0]) - 0.3) < 0.2
    long = np.linalg.norm(offsets, axis=-1) > 8.0
    assert np.any(np.asarray(open_safe) & along & long)
    assert not np.any(np.asarray(closed_safe) & along & long)


def test_the_teammate_kicks_a_self_pass_into_open_field_and_runs_onto_it(sim):
    """With the defence far and nothing to pass to, agent2d's teammate kicks the ball 10 m or
    more ahead at about its running pace and runs until it gets there."""
    style = styles.DESIGNED_STYLES["agent2d"].replace(
        pass_tendency=0.0, shoot_range=0.0, self_pass_distance=25.0
    )
    ball = (15.6, 5.0)
    state = sim.make_state(ball, pos=((5.0, 30.0), (15.0, 5.0), (50.0, 0.0), (35.0, -20.0)))
    points, cycles = controllers.intercepts(state.pos, state.ball_pos, state.ball_vel)
    shot = (jnp.array([52.5, 0.0]), jnp.float32(3.0), jnp.float32(-5.0))
    command = teammate.teammate_command(state, style, points, cycles, shot)
    run_cycles = int(command[5])
    assert bool(command[3]) and run_cycles > controllers.DRIBBLE_RUN_CYCLES
    assert 0.8 < float(np.linalg.norm(command[2])) < 1.6
    params = sim.style_params("agent2d")
    _, after, *_ = sim.run_step([state], [task.Action.NOOP], params=params.replace(style=style))
    # The step's later cycles count the run down; the ball rolls on well ahead of the teammate.
    assert controllers.DRIBBLE_RUN_CYCLES < int(after.dribbling[0, TEAMMATE]) < run_cycles
    assert np.linalg.norm(after.ball_pos[0] - after.pos[0, TEAMMATE]) > 2.0


def test_no_self_pass_is_received_past_end_x():
    """`self_pass_end_x` (real helios's long kicks end short of x 45): the open field's best
    self pass ends beyond x 24, none ends past it with end_x 24."""
    dribbler, ball_pos, ball_vel, defence = _jnp_case(CASES["open field"])
    free = controllers.self_pass(dribbler, ball_pos, ball_vel, defence, 25.0, 50.0)
    bounded = controllers.self_pass(dribbler, ball_pos, ball_vel, defence, 25.0, 24.0)
    assert bool(free[3]) and float(free[0][0]) > 24.0
    assert bool(bounded[3]) and float(bounded[0][0]) <= 24.0


def test_the_teammate_reaches_its_self_pass_without_running_into_the_ball(sim):
    """IntentionNormalDribble's doDash: a dash that would run into the ball ends the run, so
    the teammate takes the ball it ran onto with a kick. In rcssserver a collision sends the
    ball back at -0.1 of its speed (real base and helios: about 0.01 a trial)."""
    style = styles.DESIGNED_STYLES["agent2d"].replace(
        pass_tendency=0.0, shoot_range=0.0, self_pass_distance=25.0
    )
    params = sim.style_params("agent2d").replace(style=style)
    states = [
        sim.make_state(
            (15.6, y), pos=((5.0, 30.0), (15.0, y), (50.0, 0.0), (35.0, -20.0)), body=(0, b, 0, 0)
        )
        for y in (-8.0, -3.0, 0.0, 5.0)
        for b in (-0.3, 0.0, 0.3)
    ]
    collisions, kicks_after_run = 0, 0
    for step in range(30):
        before = states
        _, after, *_ = sim.run_step(states, [task.Action.NOOP] * len(states), params=params)
        for i, old in enumerate(before):
            ball_vel, new_vel = np.asarray(old.ball_vel), after.ball_vel[i]
            near = np.linalg.norm(after.ball_pos[i] - after.pos[i, TEAMMATE]) < 1.2
            # A collision: the ball's velocity times -0.1, then the ball's decay (0.94).
            reversed_ = np.linalg.norm(new_vel + 0.094 * ball_vel) < 0.03
            bounced = near and reversed_ and np.linalg.norm(ball_vel) > 0.2
            collisions += bool(bounced)
            sped_up = np.linalg.norm(new_vel) > np.linalg.norm(ball_vel) + 0.3
            kicks_after_run += bool(step > 5 and sped_up)
        states = [jax.tree.map(lambda x, i=i: jnp.asarray(x[i]), after) for i in range(len(states))]
    assert collisions == 0
    assert kicks_after_run >= len(states)  # every teammate reached its ball and kicked on
