"""relvis-warp: NVIDIA Warp kernels for relativistic image processing.

The public API. Shapes, units and the conventions each function follows are in its docstring and
in docs/equations.md (equation -> function -> test).

Importing the package makes Warp quiet (no start-up banner or module-load lines) unless Warp was configured
first; see ``relvis_warp._arrays`` for the rule and the ways to keep Warp's output.
"""

# first: importing _arrays sets Warp's log level before any other module can start Warp
from ._arrays import default_device, to_numpy  # isort: skip
from .camera import intrinsics, intrinsics_from_pixels, project_points, projection, projection4d, sensor_projection
from .corners import FastDetector, default_capacity, fast
from .frames import (
    FramePass,
    Superimposer,
    apply_lut,
    green_ratio,
    map_histograms,
    sensor_intensities,
    sensor_intensity,
    sensor_lut,
    sensor_map,
    superimpose,
)
from .histograms import histogram, histogram_peaks
from .lorentz import (
    boost,
    boost_matrix,
    boost_velocity,
    compose,
    inverse,
    lorentz_factor,
    poincare,
    rapidity,
    transform,
    wigner_rotation,
)
from .mask import apply_mask, parabolic_mask
from .metric import (
    characteristic_polynomials,
    compare_printed,
    direction_matrices,
    direction_polynomials,
    metric_grid,
    metric_product,
    metric_surface,
    metric_surface_grid,
    path_matrices,
    printed_polynomials,
)
from .parallel import cpu_threads, set_cpu_threads
from .rotation import (
    dof_four_vector,
    plane_rotation,
    rotate4d,
    rotation4d,
    rotation4d_factored,
    rotation4d_small_angle,
    small_angle_error_bound,
    temporal_angles,
    temporal_factor,
    translation4d,
)
from .schlingel import (
    dof_counts,
    schlingel_dominant,
    schlingel_membership,
    schlingel_plane,
    schlingel_project,
)

__version__ = "0.1.0"

__all__ = [
    "default_device", "to_numpy", "cpu_threads", "set_cpu_threads",
    "lorentz_factor", "rapidity", "boost_matrix", "boost", "compose", "inverse", "boost_velocity",
    "wigner_rotation", "transform", "poincare",
    "plane_rotation", "rotation4d", "rotate4d", "temporal_angles", "rotation4d_factored", "rotation4d_small_angle",
    "small_angle_error_bound", "temporal_factor", "translation4d", "dof_four_vector",
    "schlingel_project", "schlingel_plane", "schlingel_membership", "schlingel_dominant", "dof_counts",
    "path_matrices", "characteristic_polynomials", "direction_matrices", "direction_polynomials", "metric_product",
    "metric_surface", "metric_grid", "metric_surface_grid", "printed_polynomials", "compare_printed",
    "superimpose", "Superimposer", "FramePass", "sensor_intensity", "sensor_intensities", "sensor_lut", "sensor_map",
    "apply_lut", "map_histograms", "green_ratio", "parabolic_mask", "apply_mask", "histogram", "histogram_peaks",
    "fast", "FastDetector", "default_capacity",
    "intrinsics", "intrinsics_from_pixels", "projection", "project_points", "sensor_projection", "projection4d",
]
