import platform
from pathlib import Path

import numpy as np
import pytest
import torch

from sma_model.provenance import PACKAGES, PROJECT_PACKAGES, code_digest, describe, environment


def test_the_environment_names_what_is_installed_and_the_machine():
    env = environment()
    assert set(env["packages"]) == set(PACKAGES)
    assert env["packages"]["numpy"] == np.__version__ and env["packages"]["torch"] == torch.__version__
    assert env["python"] == platform.python_version()
    assert env["torch_cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert env["cpu"] and env["numpy_blas"] != "not found"
    line = describe(env)
    assert env["cpu"] in line and f"NumPy {np.__version__}" in line and "MuJoCo " in line
    assert env["code"] == code_digest() and f"project code {env['code']}" in line


def test_the_code_digest_follows_the_code_not_its_comments_or_docstrings(tmp_path):
    for package in PROJECT_PACKAGES:
        (tmp_path / package).mkdir()
        (tmp_path / package / "__init__.py").write_text('"""A package."""\n')
    module = tmp_path / "trackers" / "filter.py"
    module.write_text('def gain(x):\n    """Twice x."""\n    return 2 * x\n')
    first = code_digest(tmp_path)
    module.write_text('def gain(x):\n    """Two times x, reworded."""\n\n    return 2*x  # doubled\n')
    assert code_digest(tmp_path) == first
    module.write_text('def gain(x):\n    """Twice x."""\n    return 3 * x\n')
    assert code_digest(tmp_path) != first
    module.write_text('def gain(x):\n    """Twice x."""\n    return 2 * x\n')
    assert code_digest(tmp_path) == first
    module.rename(tmp_path / "sma_model" / "filter.py")  # the same code in another module is other code
    assert code_digest(tmp_path) != first
    assert len(first) == 12 and int(first, 16) >= 0


def test_a_missing_package_is_none_not_an_error(monkeypatch):
    import sma_model.provenance as provenance

    monkeypatch.setattr(provenance, "PACKAGES", (*PACKAGES, "no-such-distribution-here"))
    assert provenance.environment()["packages"]["no-such-distribution-here"] is None


def test_numpy_blas_is_found_through_a_linked_environment(tmp_path, monkeypatch):
    import types

    import sma_model.provenance as provenance

    found = provenance.environment()["numpy_blas"]
    site = tmp_path / "linked-site-packages"
    site.symlink_to(Path(np.__file__).resolve().parent.parent)  # as a venv linked from elsewhere reads it
    linked = types.SimpleNamespace(__file__=str(site / "numpy" / "__init__.py"))
    monkeypatch.setattr(provenance, "np", linked)
    assert provenance.environment()["numpy_blas"] == found != "not found"


def test_training_runs_on_its_own_thread_counts_and_gives_the_callers_back():
    import torch
    from threadpoolctl import threadpool_info, threadpool_limits

    from sma_model.threads import TRAINING_THREADS, training_threads

    def counts():
        return torch.get_num_threads(), {lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"}

    callers = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with threadpool_limits(limits=1, user_api="blas"):
            with pytest.raises(RuntimeError, match="inside"), training_threads():
                assert counts() == (TRAINING_THREADS, {TRAINING_THREADS})
                raise RuntimeError("inside")
            assert counts() == (1, {1})  # given back, also after the block raised
    finally:
        torch.set_num_threads(callers)
