"""Deployment formats of the student: ONNX export and an onnxruntime inference wrapper."""

from nser.deploy.onnx import OnnxStudent, export_student_onnx

__all__ = ["OnnxStudent", "export_student_onnx"]
