from __future__ import annotations

import numpy as np
from PIL import Image

import envs
from mp_planner.predictors import make_predictor
from mp_planner.viz import draw_frame, save_gif


def test_frames_and_gif(tmp_path):
    env = envs.make("intersection")
    _, info = env.reset(seed=0)
    scene = info["scene"]
    prediction = make_predictor("cv", horizon=15).predict(scene)
    frame = draw_frame(scene, prediction, None, {0: [scene.current_xy[0]]})
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    assert frame.std() > 0  # not a blank image
    out = save_gif([frame, 255 - frame], tmp_path / "a.gif")  # PIL merges equal frames
    with Image.open(out) as gif:
        assert gif.n_frames == 2
    assert not list(tmp_path.glob(".*"))  # no temporary file left behind
    # every 2nd of 4 distinct frames, played at half the rate: the same 0.8 s
    frames = [np.full_like(frame, 60 * i) for i in range(4)]
    out = save_gif(frames, tmp_path / "b.gif", fps=5.0, every=2)
    with Image.open(out) as gif:
        assert gif.n_frames == 2 and gif.info["duration"] == 400
