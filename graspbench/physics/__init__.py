"""Dynamic checks of kinematic grasps in MuJoCo: the hold test (`hold`) and how well each analytic
score predicts it (`agreement`). See docs/physics.md."""

from graspbench.physics.hold import (
    DIRECTIONS,
    HandHoldGains,
    HoldConfig,
    HoldError,
    HoldResult,
    HoldTester,
    hand_hold_gains,
)

__all__ = ["DIRECTIONS", "HandHoldGains", "HoldConfig", "HoldError", "HoldResult", "HoldTester", "hand_hold_gains"]
