"""``lpre-sym chart`` and ``lpre-sym continuation``: the JSON equals what the API returns; bad input is one line."""

import json
import textwrap

import pytest

import lpre_sym as ls
from lpre_sym.cli import main

HAYES = textwrap.dedent("""
    import lpre_sym as ls
    def build(**params):
        m = ls.Model("hayes")
        x = m.state("x")
        a = m.parameter("a", params.get("a", -1.0))
        b = m.parameter("b", params.get("b", -2.0))
        m.ode(x, a * x + b * m.delay(x, 1.0, name="d"))
        return m
    """)


@pytest.fixture
def model_file(tmp_path):
    p = tmp_path / "hayes.py"
    p.write_text(HAYES)
    return str(p)


def _strict(d):
    return json.loads(json.dumps(d, allow_nan=False))


def test_continuation_json_equals_api(model_file, capsys):
    assert main(["continuation", model_file, "--param", "a=-1:1", "--f-max", "2", "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    br = ls.continuation(ls.load_model(model_file), "a", -1.0, 1.0, f_max=2.0)
    assert got == _strict(br.to_dict())
    assert [e["kind"] for e in got["events"]] == ["hopf"]


def test_continuation_text_and_out(model_file, tmp_path, capsys):
    out = tmp_path / "br.json"
    assert main(["continuation", model_file, "--param", "a=-1:1", "--set", "b=-2", "--f-max", "2",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "hopf at a = " in text and f"wrote {out}" in text
    assert json.loads(out.read_text())["name"] == "a"
    assert main(["continuation", model_file, "--param", "a=-1:1", "--out", str(out)]) == 6   # exists


def test_chart_json_equals_api(model_file, tmp_path, capsys):
    args = ["chart", model_file, "--x", "a=-2:1", "--y", "b=-3:1", "--f-max", "1", "--scan", "4"]
    assert main(args + ["--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    ch = ls.stability_chart(ls.load_model(model_file), {"a": (-2.0, 1.0), "b": (-3.0, 1.0)}, f_max=1.0, scan=4)
    assert got == _strict(ch.to_dict())
    png = tmp_path / "c.png"
    assert main(args + ["--out", str(png)]) == 0 and png.stat().st_size > 0
    capsys.readouterr()


@pytest.mark.parametrize("argv,code,text", [
    (["continuation", "{f}", "--param", "a=-1"], 2, "NAME=A:B"),
    (["continuation", "{f}", "--param", "q=0:1"], 3, "'q' is not a parameter"),
    (["continuation", "{f}", "--param", "a=1:1"], 3, "start"),
    (["chart", "{f}", "--x", "a=0:1", "--y", "a=0:1"], 2, "same parameter"),
    (["chart", "{f}", "--x", "a=0:1", "--y", "b=0:1", "--out", "c.txt"], 2, "--out"),
    (["chart", "{f}", "--x", "a=0:x", "--y", "b=0:1"], 2, "--x a"),
])
def test_bad_input_is_one_line(model_file, capsys, argv, code, text):
    rc = main([a.format(f=model_file) for a in argv])
    err = capsys.readouterr().err.strip()
    assert rc == code and text in err and len(err.splitlines()) == 1 and "Traceback" not in err
