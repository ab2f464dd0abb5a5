"""The scripted teammate's pass rule: it passes only to an agent far enough ahead of it."""

import numpy as np

from otlpp_jax import task

# The teammate has the ball 22.5 m from the goal centre, the agent is 16.0 m from it (6.5 m
# nearer), the defence is far off the passing line, and the teammate is too far out to shoot.
BALL = (30.0, 0.0)
POSITIONS = ((40.0, 10.0), (29.6, 0.0), (52.5, 0.0), (45.0, -25.0))
LEAD_M = 22.5 - float(np.hypot(52.5 - 40.0, 10.0))


def _kick_angle_to_agent(sim, pass_lead):
    """Angle (radians) between the ball's velocity after one step and the teammate-to-agent
    line, for an always-passing teammate that needs the agent `pass_lead` metres nearer."""
    params = sim.style_params("agent2d")
    style = params.style.replace(
        pass_tendency=1.0, pass_opening=0.0, pass_lead=pass_lead, shoot_range=8.0
    )
    state = sim.make_state(BALL, pos=POSITIONS)
    out = sim.run_step([state], [task.Action.NOOP], params=params.replace(style=style))
    velocity = out[1].ball_vel[0]
    to_agent = np.subtract(POSITIONS[0], BALL)
    cosine = velocity @ to_agent / (np.linalg.norm(velocity) * np.linalg.norm(to_agent))
    return float(np.arccos(np.clip(cosine, -1.0, 1.0)))


def test_passes_only_when_the_agent_leads_by_pass_lead(sim):
    assert 6.0 < LEAD_M < 7.0
    # Needs less lead than the agent has: the ball goes to the agent.
    assert _kick_angle_to_agent(sim, LEAD_M - 1.0) < 0.1
    # Needs more: it dribbles toward the goal instead, well off the line to the agent.
    assert _kick_angle_to_agent(sim, LEAD_M + 1.0) > 0.4
