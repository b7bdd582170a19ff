"""Segmentation of the IVC and its tributaries: each method a pure function Volume → LabelMap."""
