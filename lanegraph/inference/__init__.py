"""Inference: prediction over a dataset, evaluation, streaming, video input, ONNX export."""
