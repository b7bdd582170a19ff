"""ivccommon: the science of the IVC filter planning service as pure, typed stages.

Units: millimetres in DICOM patient coordinates (LPS) for images and surfaces.
"""

__version__ = "0.1.0"
