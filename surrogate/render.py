"""Draw an episode of the surrogate, so a person can see what happened.

`record_episode` plays one episode with a policy and returns its states stacked over time;
`render` draws them as a GIF (a path ending in .gif) or one PNG per step (any other path is a
directory that receives frame_0000.png, ...), or as a single PNG of the trails (`trails=True`).
"""

import pathlib

import jax
import jax.numpy as jnp
import matplotlib.animation as animation
import matplotlib.figure
import matplotlib.patches
import numpy as np

from otlpp_jax import task
from surrogate import env as env_module

COLOURS = ("tab:red", "tab:orange", "tab:blue", "tab:cyan")
LABELS = ("agent", "teammate", "goalie", "defender")


def record_episode(key, env, params, policy, max_steps=400):
    """States of one episode (the reset state first) and its final status, played by
    `policy(key, hfo_features) -> action`."""
    reset_key, key = jax.random.split(key)
    _, state = env.reset(reset_key, params)
    step = jax.jit(env.step)
    states, status = [state], task.Status.IN_GAME
    for _ in range(max_steps):
        key, policy_key, step_key = jax.random.split(key, 3)
        action = policy(policy_key, env_module.observe(state)[1])
        _, next_state, _, _, _, info = step(step_key, state, jnp.asarray(action), params)
        status = task.Status(int(info["status"]))
        if status != task.Status.IN_GAME:
            break
        state = next_state
        states.append(state)
    return jax.tree.map(lambda *xs: np.stack(xs), *states), status


def _draw_field(ax):
    ax.set_xlim(-task.TOLERANCE_X, task.PITCH_HALF_LENGTH + task.TOLERANCE_X)
    ax.set_ylim(-task.PITCH_HALF_WIDTH - 2, task.PITCH_HALF_WIDTH + 2)
    ax.set_aspect("equal")
    ax.set_facecolor("#3a7d44")
    ax.add_patch(
        matplotlib.patches.Rectangle(
            (0, -task.PITCH_HALF_WIDTH),
            task.PITCH_HALF_LENGTH,
            task.PITCH_WIDTH,
            fill=False,
            color="white",
        )
    )
    ax.plot(
        [task.PITCH_HALF_LENGTH] * 2,
        [-task.GOAL_HALF_WIDTH, task.GOAL_HALF_WIDTH],
        color="yellow",
        linewidth=4,
    )
    ax.set_xticks([])
    ax.set_yticks([])


def _draw_step(ax, states, t, title):
    ax.clear()
    _draw_field(ax)
    for i, (colour, label) in enumerate(zip(COLOURS, LABELS, strict=True)):
        ax.plot(states.pos[: t + 1, i, 0], states.pos[: t + 1, i, 1], color=colour, alpha=0.4)
        ax.scatter(*states.pos[t, i], color=colour, s=60, label=label, zorder=3)
    ax.plot(states.ball_pos[: t + 1, 0], states.ball_pos[: t + 1, 1], color="white", alpha=0.5)
    ax.scatter(*states.ball_pos[t], color="white", edgecolor="black", s=25, zorder=4)
    ax.set_title(title, fontsize=9)
    ax.legend(loc="lower left", fontsize=7)


def render(states, path, status=None, fps=10, trails=False):
    """Draw `states` (stacked over time, from `record_episode`) to `path`; returns the path."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    num_steps = states.pos.shape[0]
    outcome = "" if status is None else f" -> {task.Status(status).name}"
    fig = matplotlib.figure.Figure(figsize=(6, 7))
    ax = fig.subplots()
    try:
        if trails:
            _draw_step(ax, states, num_steps - 1, f"{num_steps} steps{outcome}")
            fig.savefig(path, dpi=100)
        elif path.suffix == ".gif":
            frames = animation.FuncAnimation(
                fig,
                lambda t: _draw_step(ax, states, t, f"step {t}/{num_steps - 1}{outcome}"),
                frames=num_steps,
            )
            frames.save(path, writer=animation.PillowWriter(fps=fps))
        else:
            path.mkdir(parents=True, exist_ok=True)
            for t in range(num_steps):
                _draw_step(ax, states, t, f"step {t}/{num_steps - 1}{outcome}")
                fig.savefig(path / f"frame_{t:04d}.png", dpi=80)
    finally:
        fig.clear()
    return path
