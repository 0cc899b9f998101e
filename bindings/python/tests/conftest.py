"""Where the tests find their data: the C fixtures (TACTILE_FIXTURES, by
default out/c-fixtures of this checkout, made by tests/c/make_fixtures.py)
and the repository's own files (the header, capi/abi/layout.txt)."""

import os
import pathlib

import numpy as np
import pytest

REPO = pathlib.Path(__file__).resolve().parents[3]
FIXTURES = pathlib.Path(os.environ.get("TACTILE_FIXTURES", REPO / "out" / "c-fixtures"))
PAIRS = ("pair00", "pair01", "pair02")
ROWS, COLS = 320, 427


class Fixtures:
    """Reads the fixture files by name."""

    def __init__(self, root):
        self.root = root

    def path(self, name):
        path = self.root / name
        if not path.is_file():
            pytest.fail(f"missing fixture {path}: run `.venv/bin/python tests/c/make_fixtures.py "
                        f"target/debug/tactile {self.root}` (or set TACTILE_FIXTURES)")
        return path

    def image(self, pair, side, which):
        return np.fromfile(self.path(f"{pair}_{side}_{which}.rgb"), np.uint8).reshape(ROWS, COLS, 3)

    def pair(self, pair):
        """{(side, which): image} for one reference pair."""
        return {(side, which): self.image(pair, side, which)
                for side in ("left", "right") for which in ("base", "current")}

    def tensor(self, name, shape):
        return np.fromfile(self.path(name), np.float32).reshape(shape)

    @property
    def model(self):
        return self.path("linear_hhd.onnx")


@pytest.fixture(scope="session")
def fixtures():
    return Fixtures(FIXTURES)


@pytest.fixture(scope="session")
def repo():
    return REPO
