"""Steady laminar blood flow with OpenFOAM: the case writer (:mod:`.case`) and the flow stage (:mod:`.solve`)."""

from ivccommon.cfd.solve import CfdError, run_cfd

__all__ = ["CfdError", "run_cfd"]
