"""LineMarkNet (paper §3.2): torch model for training/export, onnxruntime runtime for inference.

Only ``linemark.net.model``, ``losses``, ``dataset``, ``train`` and ``export`` import torch; the registry,
the runtime and the post-processing are torch-free.
"""
