"""``needleguide campaign``: bad arguments exit 2 with a message; --json prints one object with every figure."""

from __future__ import annotations

import json

from app.cli import main


def test_bad_arguments_are_refused(capsys) -> None:  # type: ignore[no-untyped-def]
    assert main(["campaign", "--minutes", "-1"]) == 2
    assert "--minutes" in capsys.readouterr().err
    assert main(["campaign", "--only", "nope"]) == 2
    assert "unknown campaign items ['nope']" in capsys.readouterr().err


def test_json_prints_one_object_with_the_item_figures(capsys, tmp_path) -> None:  # type: ignore[no-untyped-def]
    assert main(["campaign", "--short", "--only", "fuzz", "--minutes", "1", "--json", "--logs", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    payload = json.loads(out)
    assert out.count("\n") == 1
    (item,) = payload["items"]
    assert item["name"] == "bad_input_fuzz_decoders_and_loaders" and item["passed"]
    assert item["figures"]["examples_total"] > 0
