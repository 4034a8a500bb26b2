"""lanegraph: online lane-graph extraction from onboard video.

Centerlines of the road ahead as quadratic Bezier curves in the bird's-eye view (BEV) of a
reference camera, plus their directed connectivity, estimated from one or more frames of a
single front camera. See the README for the command line and ``docs/design.md`` for the
conventions, formats and command-line contract every module follows ("§4.2" in a docstring is a
section of that file).
"""

# Release 0.2 (the README's Status section names the release it describes).
__version__ = "0.2.0"
