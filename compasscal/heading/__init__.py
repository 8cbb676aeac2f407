"""The heading of a whole recording (layer 3): ``table.compute_heading`` applies a calibration and gives magnetic and
true heading with their uncertainty; ``conventions`` checks axis and sign conventions against the data.

The heading maths (paper eqs. 1-4) is ``compasscal.geometry.heading``.
"""
