"""Batch calibration of a fleet's logs on Dask, and compass health per vehicle (``compasscal fleet``).

Modules: ``tasks`` (discovery, SHA-256 and the per-log task over the existing calibrate / flight workflows),
``storage`` (local paths and fsspec URLs), ``identity`` (the vehicle a log came from), ``dataset`` (the Parquet results and calibration files), ``runner``
(the cluster and the batch: ``run_fleet``) and ``health`` (drift, interference, compass disagreement and field
anomalies per vehicle: ``fleet_health``). dask, distributed, pyarrow, fsspec and bokeh (the dashboard) are the ``fleet`` extra; they are imported
only when a batch runs or the dataset is read.
"""

from .dataset import latest, read_rows, write_part
from .health import Finding, VehicleHealth, fleet_health
from .runner import FleetRun, Progress, open_client, run_fleet
from .tasks import FleetOptions, calibrate_log, discover, process_log, sha256_file

__all__ = ["FleetOptions", "FleetRun", "Finding", "Progress", "VehicleHealth", "calibrate_log", "discover",
           "fleet_health", "latest", "open_client", "process_log", "read_rows", "run_fleet", "sha256_file", "write_part"]
