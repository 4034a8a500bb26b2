"""Data: the sequence format on disk, the torch Dataset with its typed Sample and Batch, the synthetic splits, nuScenes, Argoverse 2, map labels, video and pose input."""
