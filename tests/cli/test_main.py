"""`lgr`: the launcher's own commands, and the commands other packages register (`lgr.commands`
entry points; a name of two words is a command and its subcommand, looked up first)."""

from __future__ import annotations

import pytest

from lgr_cli.main import main


def test_the_usage_lists_the_registered_commands_by_their_package(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["--help"])
    out = capsys.readouterr().out
    assert stop.value.code == 0
    lines = {line.split()[0] if not line.startswith("  perception ") else " ".join(line.split()[:2]): line
             for line in out.splitlines() if line.startswith("  ")}
    for name, package in (("eval", "lgr_eval"), ("eval-ranker", "lgr_eval"), ("perception eval", "lgr_eval"),
                          ("perception dataset", "lgr_eval"), ("perception train", "lgr_perception"),
                          ("navigator", "lgr_navigator")):
        assert lines[name].endswith(f"from {package}"), lines.get(name)
    assert "record the bus into an MCAP file" in lines["record"]


@pytest.mark.parametrize("words, prog", [(["eval"], "lgr eval"), (["perception", "eval"], "lgr perception eval"),
                                         (["perception", "train"], "lgr perception train")])
def test_a_registered_command_of_one_or_two_words_runs(words, prog, capsys):
    with pytest.raises(SystemExit) as stop:
        main([*words, "--help"])
    assert stop.value.code == 0 and capsys.readouterr().out.startswith(f"usage: {prog}")


def test_an_unknown_command_is_refused(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["teleport"])
    assert stop.value.code == 2 and "unknown command 'teleport'" in capsys.readouterr().err
