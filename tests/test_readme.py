"""The README's usage snippet runs as written (in a fresh interpreter, from any directory)."""
import pathlib
import re
import subprocess
import sys

README = pathlib.Path(__file__).resolve().parent.parent / "README.md"


def test_readme_usage_snippet_runs(tmp_path):
    text = README.read_text()
    usage = text[text.index("## Usage"):]
    code = re.search(r"```python\n(.*?)```", usage, re.S).group(1)
    code += "\nassert q.shape == (model.nq,) and res.q.shape == (64, model.nq)\nassert len(distinct) >= 1\n"
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
