"""Measurement and firmware tools: the embedded Cortex-M4F image, the firmware-build helper, the
benchmarks.
"""
