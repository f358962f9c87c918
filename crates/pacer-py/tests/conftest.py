"""Shared fixtures: the `pacer` CLI binary the Python results are compared with, the checkout's
example files, and a small PNG writer (the tests need no imaging library)."""

import os
import pathlib
import struct
import subprocess
import zlib

import numpy as np
import pytest

REPO = pathlib.Path(__file__).resolve().parents[3]
CONTEXT_YAML = REPO / "examples" / "context" / "context.yaml"
# Named to the CLI explicitly: a binary's own default is the checkout it was built in.
MODEL_DIR = REPO / "models" / "default"
CAMERA_YAML = REPO / "examples" / "camera" / "pacer_training_camera.yaml"


@pytest.fixture(scope="session")
def pacer_bin():
    """The built `pacer` binary, named by PACER_BIN (e.g. target/debug/pacer); a missing one
    fails the tests that need it rather than skipping them."""
    path = os.environ.get("PACER_BIN")
    if not path or not os.access(path, os.X_OK):
        pytest.fail(
            f"PACER_BIN={path!r}: set PACER_BIN to the built `pacer` binary "
            "(cargo build -p pacer-cli; e.g. target/debug/pacer)"
        )
    return path


def run_cli(pacer_bin, *args):
    out = subprocess.run([pacer_bin, *map(str, args)], capture_output=True, text=True)
    assert out.returncode == 0, f"pacer {' '.join(map(str, args))}: {out.stderr}"
    return out.stdout


def write_png(path, array):
    """Writes an (H, W, 3) or (H, W) uint8 array as an 8-bit PNG (filter 0, one IDAT)."""
    a = np.ascontiguousarray(array, dtype=np.uint8)
    h, w = a.shape[:2]
    color = 2 if a.ndim == 3 else 0
    raw = b"".join(b"\x00" + a[r].tobytes() for r in range(h))

    def chunk(kind, data):
        c = struct.pack(">I", len(data)) + kind + data
        return c + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    png = b"\x89PNG\r\n\x1a\n"
    png += chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, color, 0, 0, 0))
    png += chunk(b"IDAT", zlib.compress(raw))
    png += chunk(b"IEND", b"")
    pathlib.Path(path).write_bytes(png)


@pytest.fixture(scope="session")
def model():
    import pacer

    return pacer.Model.load()


@pytest.fixture(scope="session")
def context():
    import pacer

    return pacer.Context.from_yaml(CONTEXT_YAML)


@pytest.fixture(scope="session")
def view():
    """A BEV view of a generated campus world: (rgb, mask, labels)."""
    import pacer

    world = pacer.World.generate("campus", seed=3, size=(400, 400))
    v = world.bev(world.random_pose(seed=1))
    return v.rgb, v.mask, v.labels
