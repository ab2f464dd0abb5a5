"""The scripted teammate's pass rule: agent2d's strict pass to the best spot near the agent,
chosen over the dribble only when that spot is worth `pass_lead` more field value than the
dribble's; and its self pass."""

import jax.numpy as jnp
import numpy as np

from otlpp_jax import task
from surrogate import controllers, defense, physics, teammate

# The teammate has the ball at (30, 0), the agent waits at (40, 10), the defence is far from
# both, and the teammate is too far out to shoot (shoot_range 8). The pass scene is on the
# halfway line, the agent just short of it and 10 m aside: an agent short of x 1 gets no
# through pass (agent2d's createThroughPass), and that far from the goal a spot's value is
# its x, so the best pass is worth a little less than the dribble.
BALL = (30.0, 0.0)
POSITIONS = ((40.0, 10.0), (29.6, 0.0), (52.5, 0.0), (45.0, -25.0))
PASS_BALL = (3.0, 0.0)
PASS_POSITIONS = ((0.5, 10.0), (2.6, 0.0), (52.5, 0.0), (45.0, -25.0))
DRIBBLE_DISTANCE = 3.0


def field_value(point):
    """agent2d's SampleFieldEvaluator, written out: x plus how far inside 40 m of the goal."""
    return point[0] + max(0.0, 40.0 - float(np.hypot(52.5 - point[0], point[1])))


def _spots(centre, distances, angles):
    return [np.add(centre, d * np.array([np.cos(a), np.sin(a)])) for d in distances for a in angles]


# The pass's spot: the best of the agent's feet and 8 directions at 2.2 and 4.4 m around it,
# counted from the line ball -> agent (all safe: the defence is far); the dribble's: the best
# of seven directions 3 m ahead of the ball.
FROM_BALL = np.arctan2(PASS_POSITIONS[0][1] - PASS_BALL[1], PASS_POSITIONS[0][0] - PASS_BALL[0])
LEAD_SPOT = max(
    [np.array(PASS_POSITIONS[0])]
    + _spots(PASS_POSITIONS[0], (2.2, 4.4), FROM_BALL + np.deg2rad(np.arange(0.0, 360.0, 45.0))),
    key=field_value,
)
DRIBBLE_SPOTS = _spots(PASS_BALL, (DRIBBLE_DISTANCE,), np.deg2rad([0, 30, -30, 60, -60, 90, -90]))
LEAD_VALUE = field_value(LEAD_SPOT) - max(map(field_value, DRIBBLE_SPOTS))


def _after_one_step(sim, *overrides, ball=BALL, positions=POSITIONS):
    """The state after one step from a scene above, for each dict of style `overrides` on
    agent2d's, too far out to shoot and dribbling DRIBBLE_DISTANCE straight ahead."""
    params = sim.style_params("agent2d")
    scene = {"shoot_range": 8.0, "dribble_distance": DRIBBLE_DISTANCE, "dribble_angle": 0.0}
    runs = [params.replace(style=params.style.replace(**scene, **o)) for o in overrides]
    states = [sim.make_state(ball, pos=positions)] * len(runs)
    return sim.run_step(states, [task.Action.NOOP] * len(runs), params=runs)[1]


def _kick_angle_to_lead_spot(sim, pass_lead):
    """Angle (radians) between the ball's velocity after one step and the line from the ball
    to the leading pass's spot, for an always-passing teammate needing `pass_lead` more value."""
    always_passes = {"pass_tendency": 1.0, "pass_opening": 0.0, "pass_lead": pass_lead}
    velocity = _after_one_step(
        sim, always_passes, ball=PASS_BALL, positions=PASS_POSITIONS
    ).ball_vel[0]
    to_spot = np.subtract(LEAD_SPOT, PASS_BALL)
    cosine = velocity @ to_spot / (np.linalg.norm(velocity) * np.linalg.norm(to_spot))
    return float(np.arccos(np.clip(cosine, -1.0, 1.0)))


def test_passes_ahead_of_the_agent_only_when_worth_pass_lead_more_than_the_dribble(sim):
    assert -3.0 < LEAD_VALUE < 0.0
    # Needs less than the pass is worth: the ball goes to the spot ahead of the agent.
    assert _kick_angle_to_lead_spot(sim, LEAD_VALUE - 1.0) < 0.1
    # Needs more: it dribbles toward the goal instead, well off the line to that spot.
    assert _kick_angle_to_lead_spot(sim, LEAD_VALUE + 1.0) > 0.4


def test_self_pass_kicks_the_ball_far_ahead_to_run_onto_in_open_field(sim):
    """agent2d's SelfPass (`self_pass_distance`): with no defender near, a teammate that never
    passes rolls the ball several metres ahead and runs after it; without one it dribbles the
    ball at its feet."""
    after = _after_one_step(
        sim, *({"pass_tendency": 0.0, "self_pass_distance": d} for d in (0.0, 12.0))
    )
    short_speed, long_speed = np.linalg.norm(after.ball_vel, axis=1)
    short_lead, long_lead = after.ball_pos[:, 0] - after.pos[:, 1, 0]
    assert long_speed > 1.25 * short_speed
    assert short_lead < 1.0 < long_lead - 0.5


def _teammate_turn_dash(state, style):
    """The teammate's (turn, dash) this cycle, and its (turn, dash) if it chased the ball."""
    points, cycles = controllers.intercepts(state.pos, state.ball_pos, state.ball_vel)
    kick_accel = physics.kick_accel(state.pos[1], state.body[1], state.ball_pos)
    shot = controllers.best_shot(
        state.ball_pos,
        state.ball_vel,
        kick_accel,
        state.pos[2:],
        state.vel[2:],
        state.body[2:],
        defense.REACH_RADII,
    )
    command = teammate.teammate_command(state, style, points, cycles, shot)[:2]
    chase = controllers.go_to(
        state.pos[1], state.vel[1], state.body[1], points[1], physics.MAX_POWER
    )
    return np.array(command), np.array(chase)


def test_helios_fetches_a_ball_the_idle_agent_is_nearer_but_leaves_it_to_a_running_one(sim):
    """Real helios heads for a loose ball it is 0-5 m farther from than a NOOP agent in
    .57-.72 of cycles, and leaves more of it to an agent running for it (`styles`
    idle_margin): the same ball, 3 m nearer the agent, with the agent standing or running at
    it."""
    ball = (30.0, 0.0)
    pos = ((24.0, 0.0), (30.0, -9.0), (52.5, 0.0), (45.0, -20.0))
    standing = sim.make_state(ball, pos=pos, body=(0.0, 1.57, 0.0, 0.0))
    running = standing.replace(vel=standing.vel.at[0].set(jnp.array([0.8, 0.0])))
    style = sim.style_params("helios").style
    command, chase = _teammate_turn_dash(standing, style)
    np.testing.assert_allclose(command, chase, rtol=1e-6)
    command, chase = _teammate_turn_dash(running, style)
    assert not np.allclose(command, chase)


def test_positioning_dashes_at_hold_power_while_the_agent_holds_a_near_ball(sim):
    """agent2d's Bhv_BasicMove: to its position at hold_power while the agent holds a ball within
    20 m (get_normal_dash_power's stamina_inc_max x 1.1), run_power while it is farther, and not
    at all within a tenth of the ball's distance of the position (Body_GoToPoint's dist_thr).
    The position is (ball x / 2, 0); the teammate stands `behind` metres short of it, facing it."""
    style = sim.style_params("agent2d").style.replace(
        support_depth=0.0,
        support_follow=0.5,
        support_offset=0.0,
        support_drift=0.0,
        support_spread=0.0,
        support_width=0.0,
        marking_response=0.0,
        run_power=80.0,
        hold_power=50.0,
    )

    def dash(ball_x, behind):
        position = ball_x / 2.0
        pos = ((ball_x - 0.5, 0.0), (position - behind, 0.0), (52.5, 0.0), (45.0, -25.0))
        state = sim.make_state((ball_x, 0.0), pos=pos, body=(0.0, 0.0, 0.0, 0.0))
        turn, power = _teammate_turn_dash(state, style)[0]
        assert turn == 0.0
        return power

    assert dash(20.0, 5.0) == 50.0  # the ball 15 m away
    assert dash(20.0, 1.5) == 50.0  # 1.5 m short, dist_thr 1.15 m
    assert dash(40.0, 5.0) == 80.0  # the ball 25 m away
    assert dash(40.0, 2.5) == 80.0  # 2.5 m short, dist_thr 2.25 m
    assert dash(40.0, 2.0) == 0.0  # 2 m short, dist_thr 2.2 m: there
    assert dash(20.0, 0.9) == 0.0  # within the 1 m floor
