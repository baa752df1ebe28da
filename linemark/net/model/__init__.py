"""The PyTorch LineMarkNet (training and export only; imports torch)."""

from linemark.net.model.linemarknet import LineMarkNet, build_model, count_parameters

__all__ = ["LineMarkNet", "build_model", "count_parameters"]
