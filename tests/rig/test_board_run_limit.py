"""The PWM board's own on-time limit follows the rig's longest trial: a backstop beyond it,
so that a run the rig allows is never cut short by the board."""

from rig.assemble import BOARD_LIMIT_GRACE_S, board_run_limit, build_twin
from rig.config import RigConfig


def test_the_board_limit_lies_beyond_the_rigs_longest_trial():
    assert board_run_limit(RigConfig()) == RigConfig().limits.trial_duration_max_s + BOARD_LIMIT_GRACE_S
    long_runs = RigConfig.model_validate({"limits": {"trial_duration_max_s": 900.0}})
    assert board_run_limit(long_runs) == 960.0
    assert board_run_limit(RigConfig.model_validate({"limits": {"trial_duration_max_s": 7200.0}})) == 3600.0


def test_the_twin_rigs_board_is_given_it():
    config = RigConfig.model_validate({"limits": {"trial_duration_max_s": 660.0}})
    rig = build_twin(config)
    try:
        assert rig.pwm.limit_s == 720.0
    finally:
        rig.close()
