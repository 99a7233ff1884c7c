"""Core: the vocabulary every layer shares.

State, reference and command types (frozen dataclasses, frame and unit in every name),
frame conversions, vehicle parameters, the parametric gain lemma, the model's
kinematics, the rigid body, the tracking metrics and real-time scheduling helpers.

Import rule: ``core`` imports nothing else of the project.
"""
