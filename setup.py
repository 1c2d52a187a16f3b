"""Build hook: the wheel carries the C sources (generated/ and c_runtime/) as hqsym/_csrc, so an
installed hqsym can build its C runtime on first use (hqsym.runtime.build_library)."""

import atexit
import shutil
import tempfile
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

HERE = Path(__file__).resolve().parent
C_TREES = {
    "generated": (
        "*.c",
        "*.h",
        "*.cmake",
        "*.json",
        "Kbuild",
        "Makefile",
        "app-config",
        ".gitignore",
    ),
    "c_runtime": (
        "*.c",
        "*.h",
        "CMakeLists.txt",
        "CMakePresets.json",
        "*.cmake",
        "*.cmake.in",
        "*.ld",
        "*.s",
        "*.S",
        "Kbuild",
        "Makefile",
        "app-config",
        "NOTICE.md",
    ),
}


class BuildPyWithCSources(build_py):
    def run(self) -> None:
        super().run()
        dest = Path(self.build_lib) / "hqsym" / "_csrc"
        for tree, patterns in C_TREES.items():
            src = HERE / tree
            if not src.is_dir():
                continue
            for pattern in patterns:
                for path in src.rglob(pattern):
                    target = dest / tree / path.relative_to(src)
                    target.parent.mkdir(parents=True, exist_ok=True)
                    shutil.copy2(path, target)


# setuptools' intermediate build folder lives outside the checkout: `pip install .` leaves no
# build/ beside the sources (where it would mix with CMake build folders). A fresh folder per build,
# removed at exit: a shared one would let files of another checkout (or an older build) with newer
# mtimes into the wheel, since build_py copies only sources newer than what is there
BUILD_BASE = Path(tempfile.mkdtemp(prefix="hqsym-setuptools-build-"))
atexit.register(shutil.rmtree, BUILD_BASE, ignore_errors=True)

setup(
    cmdclass={"build_py": BuildPyWithCSources}, options={"build": {"build_base": str(BUILD_BASE)}}
)
