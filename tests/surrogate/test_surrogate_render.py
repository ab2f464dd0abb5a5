"""`surrogate.render`: an episode drawn as a GIF, as PNG frames, and as one PNG of trails."""

import jax
import numpy as np
from PIL import Image

from surrogate import render


def _episode(run, env_index=0):
    """States of the first episode of one env of a rollout (the reset state first)."""
    done = run["terminated"][:, env_index] | run["truncated"][:, env_index]
    end = int(np.argmax(done)) if done.any() else len(done)
    initial = {
        "pos": run["initial"]["pos"][env_index],
        "ball_pos": run["initial"]["ball_pos"][env_index],
    }
    states = jax.tree.map(lambda x: x[:end, env_index], run["state"])
    stacked = states.replace(
        pos=np.concatenate([initial["pos"][None], states.pos]),
        ball_pos=np.concatenate([initial["ball_pos"][None], states.ball_pos]),
    )
    status = int(run["status"][end, env_index]) if done.any() else None
    return stacked, status


def test_render_gif_and_png_frames(sim, tmp_path):
    states, status = _episode(sim.rollout(0, "scripted"))
    states = jax.tree.map(lambda x: x[:6], states)  # a short episode keeps drawing fast
    gif = render.render(states, tmp_path / "episode.gif", status=status)
    assert gif.read_bytes()[:4] == b"GIF8"
    with Image.open(gif) as image:
        assert image.n_frames == 6
    frames = render.render(states, tmp_path / "frames", status=status)
    pngs = sorted(frames.glob("frame_*.png"))
    assert [p.name for p in pngs] == [f"frame_{t:04d}.png" for t in range(6)]
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)
    trails = render.render(states, tmp_path / "trails.png", status=status, trails=True)
    with Image.open(trails) as image:
        assert image.size[0] > 100 and image.size[1] > 100
