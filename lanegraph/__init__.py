"""lanegraph: online lane-graph extraction from onboard video.

Centerlines of the road ahead as quadratic Bezier curves in the bird's-eye view (BEV) of a
reference camera, plus their directed connectivity, estimated from one or more frames of a
single front camera. See the README for the command line and ``DESIGN.md`` (shared with the
project) for the conventions every module follows.
"""

__version__ = "0.1.0"
