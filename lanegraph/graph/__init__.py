"""The lane graph: its type, its files, clipping map lanes to a view, rasters, and PostMerge's merging of graphs."""
