"""Judging a fit (layer 2): the quality figures the data support (``figures``) and the one rule for "good"
(``verdict``).
"""
