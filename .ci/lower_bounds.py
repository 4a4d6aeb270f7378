"""Print a pip constraints file that pins every dependency of pyproject.toml to its declared lower bound."""

import re
import tomllib
from pathlib import Path

project = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())["project"]
for dep in project["dependencies"] + [d for ds in project["optional-dependencies"].values() for d in ds]:
    m = re.fullmatch(r"([A-Za-z0-9_.\-]+)(\[[^\]]*\])?>=([0-9][0-9.]*)", dep.strip())
    if m is None:
        raise SystemExit(f"pyproject.toml: dependency {dep!r} has no '>=' lower bound")
    print(f"{m.group(1)}=={m.group(3)}")
