"""`rig init DIR`: a working configuration tree to edit, from the files the package carries.

DIR/configs/ gets rig.yaml, controllers.yaml, empact.dbc, plant/empact.yaml and the
sequences; run the rig from DIR and it reads them (plant.config.config_dir: ./configs
holding a rig.yaml comes before the packaged files), or point RIG_CONFIG_DIR at them. An
existing DIR/configs is never overwritten.
"""
from __future__ import annotations

import shutil
import sys
from pathlib import Path


def register(sub) -> None:
    p = sub.add_parser("init", help="write a configuration tree to edit (DIR/configs)")
    p.add_argument("dir", metavar="DIR", nargs="?", default=".",
                   help="where configs/ goes (default: the current directory)")
    p.set_defaults(func=run)


def run(args) -> int:
    from plant.config import packaged_config_dir
    from rig.errors import UserError

    dest = Path(args.dir) / "configs"
    if dest.exists():
        raise UserError(f"{dest} exists: an operator's configuration is not overwritten "
                        "(remove it or name another DIR)")
    src = packaged_config_dir()
    if not (src / "rig.yaml").is_file():
        raise UserError(f"the package carries no configuration at {src} (a broken install?)")
    try:
        shutil.copytree(src, dest, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    except OSError as exc:
        raise UserError(f"cannot write {dest}: {exc.strerror or exc}") from None
    n = sum(1 for p in dest.rglob("*") if p.is_file())
    print(f"rig init: wrote {dest} ({n} files)")
    print(f"  run from {Path(args.dir).resolve()}: rig run configs/sequences/"
          "paper_validation.yaml --fast", file=sys.stderr)
    return 0
