"""Validate the manifest and build the extension zip with Blender's own extension tool
(shipped inside the bpy wheel). Usage: python tools/build_zip.py --out dist"""

import argparse
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def blender_ext() -> Path:
    import bpy

    path = Path(bpy.utils.system_resource("SCRIPTS")) / "addons_core/bl_pkg/cli/blender_ext.py"
    if not path.is_file():
        raise SystemExit(f"Blender's extension tool is not at {path}")
    return path


def run(*args) -> str:
    proc = subprocess.run([sys.executable, str(blender_ext()), *args], capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise SystemExit(f"blender_ext {args[0]} failed:\n{proc.stdout}{proc.stderr}")
    return proc.stdout


def build(out_dir: Path) -> Path:
    run("validate", str(ROOT))
    out_dir.mkdir(parents=True, exist_ok=True)
    run("build", "--source-dir", str(ROOT), "--output-dir", str(out_dir))
    zips = sorted(out_dir.glob("participating_media-*.zip"), key=lambda p: p.stat().st_mtime)
    return zips[-1]


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=str(ROOT / "dist"))
    print(build(Path(ap.parse_args().out)))
