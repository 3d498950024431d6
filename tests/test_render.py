"""Off-screen rendering, video/image writers and the contact sheet.

A small four-legged model built with MjSpec walks along +x; its leg bodies carry
``contact:`` sites, so the renderer colours them. Images are 160×120 so the whole
file renders about twenty frames.
"""

from __future__ import annotations

import imageio.v2 as iio2
import imageio.v3 as iio
import mujoco
import numpy as np
import pytest

from act_phys.errors import InputError
from act_phys.render import (
    CONTACT_RGBA,
    Renderer,
    camera_path,
    check_output_path,
    contact_body_ids,
    contact_sheet,
    render_frames,
    sheet_indices,
    write_png,
    write_video,
)
from act_phys.rotations import axis_angle_to_quat

W, H = 160, 120
LEGS = ("FL", "FR", "HL", "HR")


def _model(floor: bool = True) -> mujoco.MjModel:
    spec = mujoco.MjSpec()
    wb = spec.worldbody
    if floor:
        wb.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05])
    wb.add_light(pos=[0, 0, 3], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    torso = wb.add_body(name="torso", pos=[0, 0, 0.5])
    torso.add_joint(type=mujoco.mjtJoint.mjJNT_FREE, name="root")
    torso.add_geom(
        type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[-0.3, 0, 0, 0.3, 0, 0], size=[0.1, 0, 0]
    )
    for name, x, y in zip(
        LEGS, (0.25, 0.25, -0.25, -0.25), (0.12, -0.12, 0.12, -0.12), strict=True
    ):
        leg = torso.add_body(name=name, pos=[x, y, 0])
        leg.add_joint(type=mujoco.mjtJoint.mjJNT_BALL, name=name)
        leg.add_geom(
            type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[0, 0, 0, 0, 0, -0.42], size=[0.04, 0, 0]
        )
        leg.add_site(name=f"contact:{name}", pos=[0, 0, -0.45])
    # A tail whose tip body carries only a 5 mm sphere (like a spider's leg tip).
    tail = torso.add_body(name="tail", pos=[-0.3, 0, 0])
    tail.add_joint(type=mujoco.mjtJoint.mjJNT_BALL, name="tail")
    tail.add_geom(
        type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[0, 0, 0, -0.3, 0, 0.2], size=[0.03, 0, 0]
    )
    tip = tail.add_body(name="tail_tip", pos=[-0.3, 0, 0.2])
    tip.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.005, 0, 0])
    return spec.compile()


def _qpos(model: mujoco.MjModel, T: int = 30, fps: float = 30.0, speed: float = 0.6):
    t = np.arange(T) / fps
    q = np.zeros((T, model.nq))
    q[:, 0] = speed * t
    q[:, 2] = 0.5
    q[:, 3] = 1.0
    q[:, 23] = 1.0  # tail ball joint at rest
    for k, ph in enumerate((0, np.pi, np.pi, 0)):
        a = 0.6 * np.sin(2 * np.pi * 1.5 * t + ph)
        q[:, 7 + 4 * k : 11 + 4 * k] = axis_angle_to_quat(np.stack([0 * a, a, 0 * a], -1))
    return q


def _orange(img: np.ndarray) -> np.ndarray:
    """Pixels with the contact colour's hue (orange: r > g > b, clearly saturated),
    whatever the shading."""
    r, g, b = (img[..., k].astype(float) for k in range(3))
    return (r > 60) & (r > 1.5 * g) & (g > 1.3 * b)


@pytest.fixture(scope="module")
def walk():
    model = _model()
    q = _qpos(model)
    frames = render_frames(model, q, width=W, height=H, frames=[0, 10, 20], fps=30.0)
    return model, q, frames


def test_frames_shape_and_motion(walk):
    model, q, frames = walk
    assert frames.shape == (3, H, W, 3) and frames.dtype == np.uint8
    # The legs swing between frames: the images differ by more than noise.
    diff = np.abs(frames[0].astype(int) - frames[1].astype(int)).sum(axis=-1)
    assert np.count_nonzero(diff > 30) > 0.005 * W * H
    # Rendering is deterministic: the same frame twice is the same image.
    again = render_frames(model, q, width=W, height=H, frames=[0], fps=30.0)
    assert np.array_equal(again[0], frames[0])


def test_contact_bodies_are_coloured(walk):
    model, q, frames = walk
    assert contact_body_ids(model) == [model.body(n).id for n in LEGS]
    assert all(np.count_nonzero(_orange(f)) > 0.01 * W * H for f in frames)
    plain = render_frames(model, q, width=W, height=H, frames=[0], highlight_bodies=())
    assert np.count_nonzero(_orange(plain[0])) < 0.0005 * W * H
    # The caller's model is untouched (colours go to a copy).
    before = _model().geom_rgba  # a fresh, never-rendered copy
    assert not np.any(np.all(np.isclose(model.geom_rgba, CONTACT_RGBA), axis=1))
    assert np.array_equal(model.geom_rgba, before)


def test_tiny_contact_body_colours_its_bone(walk):
    model, q, _ = walk
    img = render_frames(model, q, width=W, height=H, frames=[0], highlight_bodies=["tail_tip"])
    # The 5 mm sphere alone would be a pixel or two; the bone leading to it is coloured.
    assert np.count_nonzero(_orange(img[0])) > 0.003 * W * H


def test_floor_is_visible(walk):
    _, q, frames = walk
    bare = _model(floor=False)
    sky = render_frames(bare, q, width=W, height=H, frames=[0])[0]
    floor = frames[0]
    bottom = slice(H - 8, H)
    f = floor[bottom].reshape(-1, 3).astype(float)
    s = sky[bottom].reshape(-1, 3).astype(float)
    # With a floor the bottom rows are the grey floor; without, the bluish sky.
    assert np.median(np.abs(f[:, 2] - f[:, 0])) < 20
    assert np.median(s[:, 2] - s[:, 0]) > 20
    assert np.mean(np.abs(f - s)) > 15


def test_tracking_camera_keeps_character_in_frame():
    model = _model()
    q = _qpos(model, T=60, speed=1.0)  # 2 m of travel, ~3 body lengths
    path = camera_path(model, q, fps=30.0, width=W, height=H)
    com_x = q[:, 0]
    assert path.lookat[-1, 0] - path.lookat[0, 0] > 0.6 * (com_x[-1] - com_x[0])
    everything = ["torso", *LEGS]
    frames = render_frames(
        model, q, width=W, height=H, frames=[0, 30, 59], highlight_bodies=everything
    )
    for img in frames:
        ys, xs = np.nonzero(_orange(img))
        assert xs.size > 0.02 * W * H
        # Not cut by the border, and roughly centred.
        assert xs.min() > 0 and xs.max() < W - 1 and ys.min() > 0 and ys.max() < H - 1
        assert abs(0.5 * (xs.min() + xs.max()) - W / 2) < 0.2 * W


def test_render_rejects_bad_input():
    model = _model()
    q = _qpos(model, T=4)
    with pytest.raises(InputError, match="nq"):
        render_frames(model, q[:, :5], width=W, height=H)
    with pytest.raises(InputError, match="camera"):
        render_frames(model, q, width=W, height=H, camera="nope")
    with pytest.raises(InputError, match="torso"):
        render_frames(model, q, width=W, height=H, highlight_bodies=["wing"])
    with pytest.raises(InputError, match="out of range"):
        render_frames(model, q, width=W, height=H, frames=[7])
    bad = q.copy()
    bad[2, 0] = np.nan
    with pytest.raises(InputError, match="frame 2"):
        render_frames(model, bad, width=W, height=H)


def test_renderer_context_closes_cleanly():
    model = _model()
    with Renderer(model, W, H) as r:
        assert isinstance(r.backend, str) and r.backend
    with pytest.raises(InputError, match="closed"):
        r.render()


# ---------------------------------------------------------------------- outputs


def test_contact_sheet_grid_and_labels():
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 255, size=(5, 30, 40, 3), dtype=np.uint8)
    sheet = contact_sheet(frames, 3, gap=4)
    assert sheet.shape == (2 * 30 + 3 * 4, 3 * 40 + 4 * 4, 3)
    # Tile (row 1, col 1) holds frame 4 exactly.
    y, x = 4 + 30 + 4, 4 + 40 + 4
    assert np.array_equal(sheet[y : y + 30, x : x + 40], frames[4])
    labelled = contact_sheet(frames, 3, labels=[f"frame {i}" for i in range(5)], gap=4)
    assert labelled.shape == sheet.shape
    changed = np.any(labelled != sheet, axis=-1)
    assert changed.any()
    # Labels stay in the top-left of each tile.
    assert not changed[4 + 20 : 4 + 30, :].any()
    assert sheet_indices(60, 6) == [0, 12, 24, 35, 47, 59]
    assert sheet_indices(3, 6) == [0, 1, 2]
    with pytest.raises(InputError):
        contact_sheet(frames, 2, labels=["a"])


def test_writers_round_trip(tmp_path, walk):
    _, _, frames = walk
    png = write_png(frames[0], tmp_path / "f.png")
    assert np.array_equal(iio.imread(png), frames[0])
    gif = write_video(frames, tmp_path / "v.gif", fps=10)
    back = iio.imread(gif, index=None)
    assert back.shape[0] == 3 and back.shape[1:3] == (H, W)
    # GIF quantises to a palette: close, not exact.
    assert np.mean(np.abs(back[..., :3].astype(int) - frames.astype(int))) < 8
    mp4 = write_video(frames, tmp_path / "v.mp4", fps=10)
    with iio2.get_reader(mp4) as reader:
        got = np.stack(list(reader.iter_data()))
        assert reader.get_meta_data()["fps"] == pytest.approx(10)
    assert got.shape == (3, H, W, 3)
    assert np.mean(np.abs(got.astype(int) - frames.astype(int))) < 12
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.png", "v.gif", "v.mp4"]


def test_odd_size_mp4_is_padded(tmp_path):
    frames = np.full((2, 31, 41, 3), 128, dtype=np.uint8)
    mp4 = write_video(frames, tmp_path / "odd.mp4", fps=5)
    with iio2.get_reader(mp4) as reader:
        assert np.stack(list(reader.iter_data())).shape == (2, 32, 42, 3)


def test_nothing_written_on_error(tmp_path):
    frames = np.zeros((2, 16, 16, 3), dtype=np.uint8)
    with pytest.raises(InputError, match=r"\.mp4"):
        check_output_path(tmp_path / "out.avi")
    with pytest.raises(InputError, match="PNG"):
        check_output_path(tmp_path / "out.gif", sheet=True)
    with pytest.raises(InputError):
        write_video(frames, tmp_path / "out.webm", fps=10)
    with pytest.raises(InputError, match="uint8"):
        write_video(frames.astype(float), tmp_path / "out.gif", fps=10)
    with pytest.raises(InputError, match="fps"):
        write_video(frames, tmp_path / "out.gif", fps=0)
    with pytest.raises(InputError):
        write_png(frames, tmp_path / "out.png")
    assert list(tmp_path.iterdir()) == []
    assert check_output_path(tmp_path / "a.MP4") == "mp4"


# ---------------------------------------------------------------------- CLI


@pytest.fixture(scope="module")
def short_clip(tmp_path_factory):
    """40 frames of the CMU walk as an NPZ (quick to load), and a model folder."""
    import mjcf
    from act_phys.io import load, save

    d = tmp_path_factory.mktemp("cli")
    motion = load("examples/data/cmu_01_01.bvh").slice(0, 40)
    clip = save(motion, d / "walk.npz")
    folder = mjcf.build(motion.skeleton, motions=[motion]).save(d / "model")
    return clip, folder


def _cli(*argv: str) -> int:
    from act_phys.cli import main

    return main(["render", *map(str, argv)])


def test_cli_png_sheet_and_gif(tmp_path, short_clip, capsys):
    clip, _ = short_clip
    size = ("--width", "64", "--height", "48")
    assert _cli(clip, "-o", tmp_path / "one.png", *size) == 0
    assert iio.imread(tmp_path / "one.png").shape == (48, 64, 3)
    out = capsys.readouterr().out
    assert "frame 20" in out and "contact bodies" in out
    assert _cli(clip, "-o", tmp_path / "sheet.png", "--sheet", "4", *size) == 0
    assert iio.imread(tmp_path / "sheet.png").shape == (2 * 48 + 3 * 4, 2 * 64 + 3 * 4, 3)
    assert _cli(clip, "-o", tmp_path / "v.gif", "--stride", "10", *size) == 0
    assert iio.imread(tmp_path / "v.gif", index=None).shape[:3] == (4, 48, 64)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["one.png", "sheet.png", "v.gif"]


def test_cli_model_folder_matches_built_model(tmp_path, short_clip):
    clip, folder = short_clip
    size = ("--width", "64", "--height", "48", "--frame", "5")
    assert _cli(clip, "-o", tmp_path / "built.png", *size) == 0
    assert _cli(clip, "--model", folder, "-o", tmp_path / "loaded.png", *size) == 0
    a = iio.imread(tmp_path / "built.png").astype(int)
    b = iio.imread(tmp_path / "loaded.png").astype(int)
    assert np.mean(np.abs(a - b)) < 1.0


def test_cli_errors_write_nothing(tmp_path, short_clip, capsys):
    clip, _ = short_clip
    assert _cli(clip, "-o", tmp_path / "out.avi") == 2
    assert ".mp4" in capsys.readouterr().err
    assert _cli(clip, "-o", tmp_path / "out.gif", "--sheet", "4") == 2
    assert _cli(clip, "-o", tmp_path / "out.png", "--frame", "400", "--width", "32") == 2
    assert "out of range" in capsys.readouterr().err
    assert _cli(clip, "--clip", "Walk", "-o", tmp_path / "out.png") == 2
    assert _cli(clip, "--model", tmp_path / "nowhere", "-o", tmp_path / "out.png") == 2
    assert list(tmp_path.iterdir()) == []
