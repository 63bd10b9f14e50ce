"""The README's Python examples, run as written: the README must stay true.

Each ```python block of README.md is either run here or named in ``NOT_RUN`` with the reason,
so that a new example cannot go unchecked by accident.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"
# first lines of the examples too slow for the suite (each renders or trains for minutes)
FIRST_IMPORT = 'import sma_env  # first, before NumPy is imported (see "Same seed, same output")\n'
NOT_RUN = {
    "from sma_env.dataset import build_dataset": "renders the built-in library at 32 views (minutes)",
    FIRST_IMPORT + "import gymnasium as gym\nfrom trackers": "trains the default kit when none is cached (3 min)",
}


def python_examples() -> dict[int, str]:
    """The README's ```python blocks, by the line each starts on."""
    text = README.read_text(encoding="utf-8")
    blocks = {}
    for match in re.finditer(r"^```python\n(.*?)^```", text, flags=re.S | re.M):
        blocks[text.count("\n", 0, match.start()) + 1] = match.group(1)
    return blocks


def example(starting: str) -> tuple[int, str]:
    """The one example that starts with ``starting``."""
    found = [(line, code) for line, code in python_examples().items() if code.startswith(starting)]
    assert len(found) == 1, f"expected one README example starting {starting!r}, found {len(found)}"
    return found[0]


def run(line: int, code: str) -> dict:
    namespace: dict = {"__name__": "readme_example"}
    exec(compile(code, f"README.md, the example at line {line}", "exec"), namespace)
    return namespace


ENV_LOOP = "import sma_env  # first: it registers the env"
TRAIN_AND_PREDICT = FIRST_IMPORT + "import gymnasium as gym\nfrom sma_model.persistence"


def test_every_example_is_run_or_excused():
    run_here = (ENV_LOOP, TRAIN_AND_PREDICT)
    for line, code in python_examples().items():
        starts = [start for start in (*run_here, *NOT_RUN) if code.startswith(start)]
        assert len(starts) == 1, f"README.md line {line}: an example neither run by this module nor in NOT_RUN"


def test_the_env_loop_scores_the_truth_as_perfect(capsys):
    run(*example(ENV_LOOP))
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) > 10
    for step, (frame, angle, mpjpe) in enumerate(line.split() for line in lines):
        assert int(frame) == step + 1  # the frame each step returns, the next one scored
        assert float(angle) == 0.0 and float(mpjpe) == 0.0


def test_training_a_model_and_scoring_its_estimate(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("SMA_ENV_CACHE", str(tmp_path / "cache"))  # its pairs, not in the user's cache
    namespace = run(*example(TRAIN_AND_PREDICT))
    assert (tmp_path / "sma.npz").is_file()
    assert namespace["features"].shape == (1, 100)
    assert namespace["estimate"].shape == namespace["env"].action_space.shape
    error = namespace["info"]["angle_error_deg"]
    assert math.isfinite(error) and 0 < error < 90
    assert any((tmp_path / "cache").glob("dataset-*.npz"))
