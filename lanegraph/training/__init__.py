"""Training: Hungarian matching, the losses, the training loop, checkpoints."""
