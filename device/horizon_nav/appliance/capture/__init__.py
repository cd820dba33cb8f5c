"""The capture state machine: a pure ``step(state, event, now_ns) -> (state, effects)``
(`machine`) over the phases of one button press, its events and effects (`model`), the
auto-exposure policies (`exposure`) and the slew guidance (`guidance`). A runner executes the
effects on the hardware and feeds the results back as events."""

from horizon_nav.appliance.capture.machine import CaptureOptions, step
from horizon_nav.appliance.capture.model import CaptureState, Failure, Phase

__all__ = ["CaptureOptions", "CaptureState", "Failure", "Phase", "step"]
