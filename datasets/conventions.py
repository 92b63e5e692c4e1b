"""The conventions every dataset file states about itself, and its schema version.

One definition, written into each sample's ``meta.json`` (``conventions``,
``schema_version``), the dataset card, EXR headers and the per-cell table's
Parquet metadata, so that a file read on its own says what its numbers mean.

Pure python: importing it never imports the renderer.
"""

from __future__ import annotations

__all__ = ["SCHEMA_VERSION", "CONVENTIONS", "UNITS"]

#: Version of the on-disk sample layout (meta.json keys, EXR channels and their
#: storage types). Bump on any change a reader must know about.
SCHEMA_VERSION = "2.0"

#: Units of the quantities in the files (by channel or key name).
UNITS = {
    "camera.Y": "W m^-2 sr^-1 (linear radiance)",
    "camera.counts": "DN (integer counts of the camera's ADC)",
    "lidar.range": "m (along the ray)",
    "lidar.intensity": "relative (dimensionless)",
    "radar.range": "m (along the beam)",
    "radar.window_start": "m (range of the waveform's first bin)",
    "radar.waveform": "relative power per range bin",
    "points": "m (terrain frame)",
    "true_range": "m (along the ray)",
    "depth": "m (z along the sensor's boresight)",
    "altitude": "m",
    "time": "s",
    "angular_rate": "rad/s (sensor frame)",
    "grid": "m (x0, y0: the grid's lower-left corner; cell: side)",
    "sun.direction": "unit vector toward the sun (terrain frame)",
}

#: Frames, poses and the pinhole model (see landsafe.terrain.frames).
CONVENTIONS = {
    "terrain_frame": "x east, y north, z up; metres; origin at the terrain centre",
    "sensor_frame": "OpenCV: +z along the boresight, +x toward increasing column, "
                    "+y toward increasing row",
    "pose": "4x4 world-from-sensor matrix: p_world = pose @ [p_sensor, 1]",
    "pixel_centre": "pixel (r, c) has its centre at (c + 0.5, r + 0.5)",
    "field_of_view": "full angle across the columns (image width); square pixels",
    "intrinsics": "3x3 K = [[f, 0, cols/2], [0, f, rows/2], [0, 0, 1]], "
                  "f = (cols/2) / tan(fov/2), pixel units, pinhole, no distortion",
    "range": "distance along the ray, never z-depth (z-depth is 'depth')",
    "images": "arrays are (rows, cols) = (y, x) in the sensor image; "
              "safety grids (ny, nx) with row j at y0 + (j + 0.5) * cell",
    "units": UNITS,
}
