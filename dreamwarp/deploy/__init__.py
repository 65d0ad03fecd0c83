# SPDX-License-Identifier: MIT
"""Deployment: policies exported as ONNX models of one control step with their contract (docs/deployment.md).

:mod:`~dreamwarp.deploy.graphs` (the torch step of each policy kind), :mod:`~dreamwarp.deploy.metadata` (the contract),
:mod:`~dreamwarp.deploy.onnx_export` (``dreamwarp export --format onnx``), :mod:`~dreamwarp.deploy.onnx_policy`
(an onnxruntime policy and its evaluation adapter). Needs the ``deploy`` extra (onnx, onnxruntime).
"""
