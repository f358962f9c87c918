"""The Python API against the `pacer` CLI (same costmaps, plans and Nav2 files), its errors,
threads and array lifetimes."""

import gc
import json
import threading
import warnings

import numpy as np
import pytest

import pacer
from conftest import CAMERA_YAML, CONTEXT_YAML, MODEL_DIR, run_cli, write_png


def assert_same_costmap(a, b, tol=1e-6):
    assert a.shape == b.shape and a.dtype == np.float32 and b.dtype == np.float32
    np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
    ok = ~np.isnan(a)
    assert np.abs(a[ok] - b[ok]).max() <= tol


def cli_costmap(pacer_bin, tmp_path, rgb, mask):
    tmp_path.mkdir(parents=True, exist_ok=True)
    write_png(tmp_path / "bev.png", rgb)
    args = ["costmap", "--bev", tmp_path / "bev.png", "--context", CONTEXT_YAML, "--model", MODEL_DIR]
    if mask is not None:
        write_png(tmp_path / "mask.png", mask.astype(np.uint8) * 255)
        args += ["--mask", tmp_path / "mask.png"]
    run_cli(pacer_bin, *args, "--out", tmp_path / "out")
    return np.load(tmp_path / "out" / "costmap.npy")


def test_costmap_equals_the_cli(pacer_bin, tmp_path, model, context, view):
    rgb, mask, _ = view
    ours = model.costmap(rgb, context, mask)
    assert ours.shape == mask.shape and np.isnan(ours[~mask]).all()
    assert not np.isnan(ours[mask]).any()
    assert_same_costmap(ours, cli_costmap(pacer_bin, tmp_path, rgb, mask))
    # The encoded context gives the same costmap; no mask: every cell valid.
    assert_same_costmap(model.costmap(rgb, context.encode(model), mask), ours, tol=0.0)
    full = model.costmap(rgb, context)
    assert not np.isnan(full).any()
    assert_same_costmap(full, cli_costmap(pacer_bin, tmp_path / "nomask", rgb, None))


def test_context_from_arrays_equals_the_yaml(model, context, view):
    pairs = context.pairs()
    names = [(a or "", b or "") for a, b in context.names]
    built = pacer.Context(pairs, names=names)
    assert len(built) == len(context) and built.patch_size == (32, 32)
    assert built.names == context.names
    rgb, mask, _ = view
    assert_same_costmap(model.costmap(rgb, built, mask), model.costmap(rgb, context, mask), 0.0)
    # Swapping each pair changes the costmap.
    swapped = pacer.Context([(b, a) for a, b in pairs])
    assert not np.allclose(model.costmap(rgb, swapped, mask)[mask], model.costmap(rgb, context, mask)[mask])


def test_a_resized_bev_warns_and_comes_back_at_its_size(pacer_bin, tmp_path, model, context, view):
    rgb, mask, _ = view
    big = np.repeat(np.repeat(rgb, 2, axis=0), 2, axis=1)
    big_mask = np.repeat(np.repeat(mask, 2, axis=0), 2, axis=1)
    with pytest.warns(UserWarning, match="resized to 256 x 128"):
        ours = model.costmap(big, context, big_mask)
    assert ours.shape == (256, 512)
    assert_same_costmap(ours, cli_costmap(pacer_bin, tmp_path, big, big_mask))


def test_non_contiguous_arrays_are_read_as_their_values(model, context, view):
    rgb, mask, _ = view
    wide = np.zeros((rgb.shape[0], rgb.shape[1], 6), np.uint8)
    wide[:, :, ::2] = rgb
    strided = wide[:, :, ::2]
    assert not strided.flags["C_CONTIGUOUS"]
    assert_same_costmap(model.costmap(strided, context, mask), model.costmap(rgb, context, mask), 0.0)


def test_plans_equal_the_cli(pacer_bin, tmp_path, model, context, view):
    rgb, mask, _ = view
    cost = model.costmap(rgb, context, mask)
    np.save(tmp_path / "c.npy", cost)
    h, w = cost.shape
    cells = np.argwhere(mask)
    start, goal = tuple(cells[-1]), tuple(cells[len(cells) // 3])
    for lam, unknown in [(10.0, None), (2.5, None), (10.0, 0.5)]:
        args = ["plan", "--costmap", tmp_path / "c.npy", "--start", f"{start[0]},{start[1]}",
                "--goal", f"{goal[0]},{goal[1]}", "--lambda", lam, "--json"]
        if unknown is not None:
            args += ["--unknown-cost", unknown]
        cli = json.loads(run_cli(pacer_bin, *args))
        ours = pacer.plan(cost, start, goal, lam=lam, unknown_cost=unknown)
        assert ours.cells.tolist() == cli["path"]
        assert ours.cost == pytest.approx(cli["cost"], abs=1e-9)
        assert ours.length == pytest.approx(cli["length_cells"], abs=1e-9)
        assert len(ours) == len(cli["path"]) and tuple(ours.cells[0]) == start


def test_nav2_files_are_the_clis_and_read_back(pacer_bin, tmp_path, model, context, view):
    rgb, mask, _ = view
    cost = model.costmap(rgb, context, mask)
    cli = cli_costmap(pacer_bin, tmp_path, rgb, mask)
    (tmp_path / "mine").mkdir()
    yaml, pgm = pacer.to_nav2(cost, tmp_path / "mine" / "costmap")
    assert str(yaml).endswith("costmap.yaml") and str(pgm).endswith("costmap.pgm")
    for name in ["costmap.yaml", "costmap.pgm"]:
        assert (tmp_path / "mine" / name).read_bytes() == (tmp_path / "out" / name).read_bytes(), name
    back = pacer.read_costmap(yaml)
    np.testing.assert_array_equal(np.isnan(back), np.isnan(cost))
    ok = ~np.isnan(cost)
    assert np.abs(back[ok] - cost[ok]).max() <= 0.5 / 98 + 1e-6  # PGM quantisation
    assert_same_costmap(pacer.read_costmap(tmp_path / "out" / "costmap.npy"), cli, 0.0)


def test_two_threads_give_the_sequential_results(model, context, view):
    rgb, mask, _ = view
    enc = context.encode(model)
    frames = [np.roll(rgb, k, axis=1) for k in range(6)]
    sequential = [model.costmap(f, enc, mask) for f in frames]
    results = [[None] * len(frames) for _ in range(2)]

    def work(t):
        for i, f in enumerate(frames):
            results[t][i] = model.costmap(f, enc if t == 0 else context, mask)

    threads = [threading.Thread(target=work, args=(t,)) for t in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
        assert not t.is_alive(), "deadlock: a costmap thread did not finish"
    for r in results:
        for a, b in zip(r, sequential):
            assert_same_costmap(a, b, 0.0)


def test_arrays_outlive_the_model(context, view):
    rgb, mask, _ = view
    m = pacer.Model.load()
    enc = context.encode(m)
    out = m.costmap(rgb, enc, mask)
    expected = out.copy()
    del m
    gc.collect()
    assert out.flags["OWNDATA"] or out.base is not None
    np.testing.assert_array_equal(out, expected)
    # The encoded context keeps its model alive.
    m2 = pacer.Model.load()
    with pytest.raises(pacer.PacerError, match="context: encoded by another model"):
        m2.costmap(rgb, enc, mask)


def test_model_info(model):
    info = model.info
    assert info["kind"] in ("match", "unet") and info["parameters"] > 1000
    assert info["config"]["kind"] == info["kind"] and info["threads"] >= 1
    assert info["path"].endswith("default")


def test_demo_view_gives_the_clis_demo(pacer_bin, tmp_path, model):
    """`pacer.demo_view` is `pacer demo`'s view: the same costmaps (realistic and inverted)
    and the same A* paths between the same endpoints."""
    run_cli(pacer_bin, "demo", "--out", tmp_path, "--model", MODEL_DIR)
    v = pacer.demo_view(seed=0)
    assert v.rgb.shape == (128, 256, 3) and v.mask.shape == (128, 256)
    assert len(v.terrains) >= 3 and int(v.labels[v.mask].max()) < len(v.terrains)
    assert v.mask[v.start] and v.mask[v.goal]
    assert len(v.context) == 3 and all(a and b for a, b in v.context.names)
    inverted = v.context.inverted()
    assert inverted.names == [(b, a) for a, b in v.context.names]
    for name, ctx in [("realistic", v.context), ("inverted", inverted)]:
        cost = model.costmap(v.rgb, ctx, v.mask)
        assert_same_costmap(cost, np.load(tmp_path / f"costmap_{name}.npy"))
        cli = json.loads((tmp_path / f"path_{name}.json").read_text())
        path = pacer.plan(cost, v.start, v.goal)
        assert path.cells.tolist() == cli["path"]
        assert path.cost == pytest.approx(cli["cost"], abs=1e-6)


def python_md_demo():
    """The code block of docs/PYTHON.md's "The README's demo figure" section."""
    text = (MODEL_DIR.parents[1] / "docs" / "PYTHON.md").read_text()
    section = text.split("## The README's demo figure", 1)[1]
    return section.split("```python\n", 1)[1].split("```", 1)[0]


def test_the_python_md_demo_runs(tmp_path, monkeypatch):
    """The ten lines in docs/PYTHON.md run as printed and write the figure."""
    try:
        import matplotlib
    except ImportError:
        pytest.fail("matplotlib is not installed: the docs/PYTHON.md demo needs it (.ci/run installs it)")
    matplotlib.use("Agg")
    code = python_md_demo()
    assert len(code.strip().splitlines()) <= 10, code
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "docs/PYTHON.md", "exec"), {})
    png = (tmp_path / "demo.png").read_bytes()
    assert png.startswith(b"\x89PNG") and len(png) > 10_000


def test_world_views_have_labels(view):
    rgb, mask, labels = view
    assert rgb.shape == (128, 256, 3) and rgb.dtype == np.uint8
    assert mask.shape == (128, 256) and mask.dtype == np.bool_ and mask.any()
    assert labels.shape == (128, 256) and labels.dtype == np.uint16
    world = pacer.World.generate("campus", seed=3, size=(400, 400))
    assert set(np.unique(labels[mask])) <= set(world.legend)
    assert world.rgb.shape == (400, 400, 3) and world.labels.shape == (400, 400)
    again = world.bev(world.random_pose(seed=1))
    np.testing.assert_array_equal(again.rgb, rgb)


def test_camera_frame_warp():
    frame = np.full((720, 960, 3), 128, np.uint8)
    b = pacer.bev(frame, CAMERA_YAML)
    assert b.rgb.shape == (128, 256, 3) and b.mask.shape == (128, 256) and b.labels is None
    assert b.mask.any() and (b.rgb[b.mask] == 128).all() and (b.rgb[~b.mask] == 0).all()
    with pytest.warns(UserWarning, match="calibration is scaled"):
        pacer.bev(np.full((360, 480, 3), 128, np.uint8), CAMERA_YAML)


def wall():
    """An 8 x 8 free map cut in two by a column of unknown cells."""
    c = np.zeros((8, 8), np.float32)
    c[:, 4] = np.nan
    return c


ERRORS = [
    # (what, call, message): every one raises pacer.PacerError, a ValueError.
    ("bev dtype", lambda m, c, v: m.costmap(v[0].astype(np.float64), c), "bev: expected a uint8 array of shape (H, W, 3) (RGB), got a float64 array of shape (128, 256, 3)"),
    ("bev shape", lambda m, c, v: m.costmap(v[0][:, :, 0], c), "bev: expected a uint8 array of shape (H, W, 3) (RGB), got a uint8 array of shape (128, 256)"),
    ("bev not an array", lambda m, c, v: m.costmap([1, 2, 3], c), "bev: expected a uint8 array of shape (H, W, 3) (RGB), got a list"),
    ("bev not 2:1", lambda m, c, v: m.costmap(v[0][:, :200], c), "bev: invalid model input: the BEV is 200 x 128 (width x height), not 2:1"),
    ("bev too small", lambda m, c, v: m.costmap(v[0][::8, ::8], c), "bev: invalid model input: the BEV is 32 x 16 (width x height), too small"),
    ("mask shape", lambda m, c, v: m.costmap(v[0], c, v[1][:64]), "mask: the mask is (64, 256) but the BEV is (128, 256) (height, width); they must match"),
    ("mask dtype", lambda m, c, v: m.costmap(v[0], c, v[1].astype(np.float32)), "mask: expected a bool array of shape (128, 256)"),
    ("mask all false", lambda m, c, v: m.costmap(v[0], c, np.zeros((128, 256), bool)), "mask: the mask marks no pixel valid"),
    ("context type", lambda m, c, v: m.costmap(v[0], "context.yaml"), "context: expected a pacer.Context or pacer.EncodedContext, got a str"),
    ("context patch size", lambda m, c, v: m.costmap(v[0], pacer.Context([(np.zeros((12, 12, 3), np.uint8),) * 2])), "context: the context does not fit the model in"),
    ("context encode size", lambda m, c, v: pacer.Context([(np.zeros((12, 12, 3), np.uint8),) * 2]).encode(m), "context: the context does not fit the model in"),
    ("pairs mixed sizes", lambda m, c, v: pacer.Context([(np.zeros((32, 32, 3), np.uint8), np.zeros((16, 16, 3), np.uint8))]), "pairs: "),
    ("pairs empty", lambda m, c, v: pacer.Context([]), "pairs: "),
    ("pair patch dtype", lambda m, c, v: pacer.Context([(np.zeros((32, 32, 3), np.float32), np.zeros((32, 32, 3), np.uint8))]), "pairs[0][0]: expected a uint8 array"),
    ("pair not a tuple", lambda m, c, v: pacer.Context([np.zeros((32, 32, 3), np.uint8)]), "pairs[0]: expected a (preferred, other) tuple of arrays"),
    ("names count", lambda m, c, v: pacer.Context(c.pairs(), names=[("a", "b")]), "names: 1 name pairs for 2 pairs"),
    ("context yaml missing", lambda m, c, v: pacer.Context.from_yaml("no/such/context.yaml"), "no/such/context.yaml"),
    ("model missing", lambda m, c, v: pacer.Model.load("no/such/model"), "no/such/model: cannot load the model"),
    ("threads zero", lambda m, c, v: pacer.Model.load(threads=0), "threads: must be at least 1"),
    ("costmap dtype", lambda m, c, v: pacer.plan(np.zeros((8, 8)), (0, 0), (7, 7)), "costmap: expected a float32 array of shape (H, W)"),
    ("costmap out of range", lambda m, c, v: pacer.plan(np.full((8, 8), 2, np.float32), (0, 0), (7, 7)), "costmap: cost 2 at cell (0, 0) is outside [0, 1]"),
    ("costmap inf", lambda m, c, v: pacer.plan(np.full((8, 8), np.inf, np.float32), (0, 0), (7, 7)), "costmap: cost inf at cell (0, 0) is outside [0, 1]"),
    ("lam NaN", lambda m, c, v: pacer.plan(np.zeros((8, 8), np.float32), (0, 0), (7, 7), lam=float("nan")), "lam: must be a number in [0, 1e6], got NaN"),
    ("lam negative", lambda m, c, v: pacer.plan(np.zeros((8, 8), np.float32), (0, 0), (7, 7), lam=-1), "lam: must be a number in [0, 1e6], got -1"),
    ("unknown_cost NaN", lambda m, c, v: pacer.plan(np.zeros((8, 8), np.float32), (0, 0), (7, 7), unknown_cost=float("nan")), "unknown_cost: must be a number in [0, 1e6], got NaN"),
    ("start negative", lambda m, c, v: pacer.plan(np.zeros((8, 8), np.float32), (-1, 0), (7, 7)), "start: expected (row, col) of non-negative integers, got (-1, 0)"),
    ("goal outside", lambda m, c, v: pacer.plan(np.zeros((8, 8), np.float32), (0, 0), (9, 7)), "goal (row 9, col 7) is outside the costmap of 8 x 8"),
    ("goal unreachable", lambda m, c, v: pacer.plan(wall(), (0, 0), (0, 7)), "goal (0, 7) is unreachable from start (0, 0)"),
    ("start unknown", lambda m, c, v: pacer.plan(np.full((8, 8), np.nan, np.float32), (0, 0), (7, 7)), "start (0, 0) is on an impassable (unknown) cell"),
    ("read missing", lambda m, c, v: pacer.read_costmap("no/such/costmap.npy"), "cannot read the costmap: "),
    ("nav2 max_value", lambda m, c, v: pacer.to_nav2(np.zeros((8, 8), np.float32), "/tmp/x", max_value=100), "max_value / lethal_above: "),
    ("nav2 resolution NaN", lambda m, c, v: pacer.to_nav2(np.zeros((8, 8), np.float32), "/tmp/x", resolution=float("nan")), "resolution: must be a finite number, got NaN"),
    ("world style", lambda m, c, v: pacer.World.generate("forest"), "style: "),
    ("world size", lambda m, c, v: pacer.World.generate(size=(8, 8)), "size: each side must be 16..=8192 px, got 8 x 8"),
    ("world pose NaN", lambda m, c, v: pacer.World.generate(size=64).bev((float("nan"), 0.0, 0.0)), "pose: must be a finite number, got NaN"),
    ("camera missing", lambda m, c, v: pacer.bev(np.zeros((720, 960, 3), np.uint8), "no/such/cam.yaml"), "no/such/cam.yaml"),
    ("camera frame aspect", lambda m, c, v: pacer.bev(np.zeros((700, 960, 3), np.uint8), CAMERA_YAML), "image: "),
    ("demo terrain missing", lambda m, c, v: pacer.demo_view(terrain="no/such/terrain"), "loading terrain from no/such/terrain: "),
]


@pytest.mark.parametrize("what,call,message", ERRORS, ids=[e[0] for e in ERRORS])
def test_bad_input_raises_pacer_error(what, call, message, model, context, view):
    with pytest.raises(pacer.PacerError) as e:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            call(model, context, view)
    assert isinstance(e.value, ValueError)
    assert message in str(e.value), f"{what}: {e.value}"
