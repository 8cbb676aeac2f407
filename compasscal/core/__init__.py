"""Foundations (layer 0): errors, units, plausibility limits, atomic file output, small-file reads, memory release.

No project imports beyond this folder; everything else may import these.
"""
