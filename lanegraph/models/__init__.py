"""Models: build_model, the image encoder, positional encodings, the shared transformer and heads, Ours (temporal BEV), STSU and STETR, decoding outputs into lane graphs, and checkpoints on disk."""
