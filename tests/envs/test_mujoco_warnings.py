import pytest

from stp.envs.mujoco_warnings import print_warning
from stp.tasks import get_task


def test_halfcheetah_loads_without_gymnasium_model_deprecation(
    capfd: pytest.CaptureFixture[str],
) -> None:
    get_task("halfcheetah-medium").make_env().close()
    get_task("halfcheetah-medium").make_env().close()
    assert "settotalmass" not in capfd.readouterr().err


def test_other_warnings_are_still_printed(capsys: pytest.CaptureFixture[str]) -> None:
    print_warning("Nan, Inf or huge value in QACC at DOF 0. The simulation is unstable.")
    print_warning("compiler attribute 'settotalmass' is deprecated and will be removed")
    assert capsys.readouterr().err == (
        "WARNING: Nan, Inf or huge value in QACC at DOF 0. The simulation is unstable.\n"
    )
