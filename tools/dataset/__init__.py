"""Synthetic image/mask data sets for landing-site segmentation (paper sections "3D Terrain Model
Reconstruction" and "Synthetic Segmentation Dataset Generation"), built on the CPU with trimesh/embree.

Run `python -m tools.dataset --help`.
"""
