"""Embolus transport and capture: the equation of motion (:mod:`.motion`), the flow result a clot moves
through (:mod:`.field`) and the capture stage (:mod:`.transport`)."""

from ivccommon.capture.transport import run_capture, wilson_interval

__all__ = ["run_capture", "wilson_interval"]
