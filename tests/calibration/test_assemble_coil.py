import pytest

from rig.assemble import coil_calibration
from rig.config import ConfigError, RigConfig


def test_an_impossible_coil_section_is_a_config_error_naming_the_value():
    assert coil_calibration(RigConfig()).position == pytest.approx(0.04)
    with pytest.raises(ConfigError, match=r"^coil: .*coil_magnet_position = 5 m is outside the allowed range"):
        coil_calibration(RigConfig(coil={"position_mm": 5000}))
