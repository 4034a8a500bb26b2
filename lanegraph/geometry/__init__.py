"""Geometry: rigid transforms, the pinhole camera, the cam-ground frame, BEV grids, the ground warp, Bezier curves."""
