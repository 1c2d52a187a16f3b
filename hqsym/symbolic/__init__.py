"""The mathematics: SO(3) and quaternions, references, parameters, position laws, the controller
and its certificate, the plant model, float32 evaluation.
"""
