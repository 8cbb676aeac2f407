"""The data model (layer 1): a recording, a calibration and its file, the typed quality record, axis conventions,
cleaning, and where the readings came from (provenance).
"""
