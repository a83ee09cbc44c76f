"""Deployment export (ONNX) of the stereo models."""

from .onnx import export_onnx, verify_onnx

__all__ = ["export_onnx", "verify_onnx"]
