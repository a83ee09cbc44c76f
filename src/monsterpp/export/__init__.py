"""Export of the stereo models to graphs: one ONNX graph, or the stage graphs (begin, steps, finish).

Imports: core.
"""

from .onnx import export_onnx, verify_onnx

__all__ = ["export_onnx", "verify_onnx"]
