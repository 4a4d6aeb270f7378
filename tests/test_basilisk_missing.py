"""The basilisk subcommand without Basilisk installed: one line naming the extra to install, exit 2."""

import sys
from pathlib import Path

from sgcmg import cli

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def test_basilisk_command_without_basilisk_exits_2_with_the_pip_line(monkeypatch, capsys, tmp_path):
    for name in list(sys.modules):
        if name.split(".")[0] == "Basilisk" or name.startswith("sgcmg.basilisk"):
            monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "Basilisk", None)  # an import of it raises ImportError
    code = cli.main(["basilisk", str(EXAMPLES / "array-slew.toml"), "--out", str(tmp_path / "o")])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'pip install "sgcmg[basilisk]"' in err[0]
    assert not (tmp_path / "o").exists()
