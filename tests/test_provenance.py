import platform

import numpy as np
import torch

from sma_model.provenance import PACKAGES, describe, environment


def test_the_environment_names_what_is_installed_and_the_machine():
    env = environment()
    assert set(env["packages"]) == set(PACKAGES)
    assert env["packages"]["numpy"] == np.__version__ and env["packages"]["torch"] == torch.__version__
    assert env["python"] == platform.python_version()
    assert env["torch_cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert env["cpu"] and env["numpy_blas"] != "not found"
    line = describe(env)
    assert env["cpu"] in line and f"NumPy {np.__version__}" in line and "MuJoCo " in line


def test_a_missing_package_is_none_not_an_error(monkeypatch):
    import sma_model.provenance as provenance

    monkeypatch.setattr(provenance, "PACKAGES", (*PACKAGES, "no-such-distribution-here"))
    assert provenance.environment()["packages"]["no-such-distribution-here"] is None
