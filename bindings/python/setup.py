"""Only the wheel's tag; everything else is in pyproject.toml.

The package is pure Python over ctypes, but a wheel that carries
libtactile.so (`make wheel`) is only good on the platform it was built on:
it is tagged py3-none-<platform> (any Python 3, no Python ABI) and
installs into platlib. Built without the library, it stays a pure
py3-none-any wheel.
"""

import pathlib

from setuptools import setup
from setuptools.command.bdist_wheel import bdist_wheel
from setuptools.dist import Distribution

BUNDLES_LIBRARY = any((pathlib.Path(__file__).resolve().parent / "tactile" / "lib").glob("libtactile.so*"))


class NativeDistribution(Distribution):
    def has_ext_modules(self):
        # A native library inside, though not a Python extension module.
        return BUNDLES_LIBRARY


class PlatformWheel(bdist_wheel):
    def get_tag(self):
        python, abi, platform = super().get_tag()
        return ("py3", "none", platform) if BUNDLES_LIBRARY else (python, abi, platform)


setup(distclass=NativeDistribution, cmdclass={"bdist_wheel": PlatformWheel})
