"""The synthetic world: road networks and layouts, real-map import, driving, terrain, objects, ground paint, the renderer, and the writer of synthetic datasets."""
