"""The README's Python example, run as written."""

import pathlib
import re

import numpy as np
import pytest
from PIL import Image

README = pathlib.Path(__file__).parent.parent / "README.md"


@pytest.mark.slow
def test_readme_python_example_runs_as_written(tmp_path, monkeypatch, capsys):
    block = re.search(r"<!-- api:example -->\s*```python\n(.*?)```", README.read_text(), re.S).group(1)
    monkeypatch.chdir(tmp_path)
    namespace = {}
    exec(compile(block, "README.md", "exec"), namespace)
    returns = namespace["result"].returns()
    assert set(returns) == {"representation"} and returns["representation"].shape == (2,)
    assert np.all(np.isfinite(returns["representation"]))
    assert "representation" in capsys.readouterr().out
    gif = Image.open(tmp_path / "runs" / "api" / "transfer.gif")
    assert gif.n_frames == 100
    assert (tmp_path / "runs" / "api" / "library-d32" / "library").is_dir()
