"""Reconstruction backends: the Protocol, 3D Gaussian Splatting and its CPU rasterizer."""
