"""Rewrite .whl's mujoco wheel without `mujoco/experimental/` (the studio viewer, its web client and imgui).

The device tool carries at most 64 MiB of working tree; the repository's tracked files (about 31 MB, mostly committed
results) and the full wheels (35 MB, mujoco alone 26.7 MB) went over it in session 27. Nothing outside
`mujoco/experimental/` imports it (grep of the wheel's Python), and neither MJX nor this project uses the viewer; without
it, recompressed at level 9, the wheel is 10.8 MB. The RECORD loses the removed files' lines; pip installs it as before.

    python benchmarks/slim_mujoco_wheel.py            # after ../shared/gpu/wheels.sh; rewrites the file in place
"""

import argparse
import glob
import os
import sys
import tempfile
import zipfile

DROP = "mujoco/experimental/"


def slim(path: str) -> tuple[int, int]:
    """Rewrite the wheel at `path` without DROP; returns its sizes before and after (bytes)."""
    before = os.path.getsize(path)
    fd, tmp = tempfile.mkstemp(suffix=".whl", dir=os.path.dirname(path) or ".")
    os.close(fd)
    try:
        with zipfile.ZipFile(path) as zin, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED, compresslevel=9) as zout:
            for info in zin.infolist():
                if info.filename.startswith(DROP):
                    continue
                data = zin.read(info.filename)
                if info.filename.endswith(".dist-info/RECORD"):
                    data = b"".join(line for line in data.splitlines(True) if not line.startswith(DROP.encode()))
                zout.writestr(info, data, compress_type=zipfile.ZIP_DEFLATED, compresslevel=9)
        os.replace(tmp, path)  # only a complete rewrite replaces the wheel
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return before, os.path.getsize(path)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dir", default=".whl", help="the folder of wheels (default: .whl)")
    args = parser.parse_args(argv)
    wheels = glob.glob(os.path.join(args.dir, "mujoco-[0-9]*.whl"))
    if not wheels:
        print(f"--dir: no mujoco wheel in {args.dir!r}; run ../shared/gpu/wheels.sh first", file=sys.stderr)
        return 2
    for path in wheels:
        before, after = slim(path)
        print(f"{path}: {before / 1e6:.1f} MB -> {after / 1e6:.1f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
