"""Training: Hungarian matching, the losses, the training loop (checkpoints are read and written by lanegraph.models.checkpoint)."""
