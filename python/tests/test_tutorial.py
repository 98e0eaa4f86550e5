"""The tutorial of docs/python.md (the block after `<!-- tutorial: fit-and-distance-map -->`) runs as
written and prints what the page says it computes."""
import contextlib
import io
import re

from conftest import SOURCE_DIR


def tutorial_code():
    text = (SOURCE_DIR / "docs" / "python.md").read_text()
    m = re.search(r"<!-- tutorial: fit-and-distance-map -->\s*```python\n(.*?)```", text, re.S)
    assert m, "docs/python.md: tutorial block not found"
    return m.group(1)


def test_docs_tutorial_runs(tmp_path, monkeypatch):
    code = tutorial_code()
    assert 10 <= len([l for l in code.splitlines() if l.strip()]) <= 16  # "about a dozen lines"
    monkeypatch.chdir(tmp_path)
    out = io.StringIO()
    scope = {}
    with contextlib.redirect_stdout(out):
        exec(compile(code, "docs/python.md tutorial", "exec"), scope)
    printed = out.getvalue()
    rms = float(re.search(r"fit RMS ([0-9.]+) mm", printed).group(1))
    assert rms < 0.05
    d = float(re.search(r"min distance ([0-9.]+) mm", printed).group(1))
    assert 0 < d <= 1.5 + 0.05  # the capitate's base is 1.5 mm from a data point (fit error < 0.05 mm there)
    area = float(re.search(r"contact area \(< 2 mm\) ([0-9.]+) mm", printed).group(1))
    assert area > 0
    assert scope["m"].penetrating == 0
