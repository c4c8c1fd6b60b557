"""The pause statistic, written once for both runs (layer 4, below `step`).

A run is cut into pause windows of `pause_window_steps` steps; a window's velocity is the
distance travelled in it over its duration, and the window is paused where that velocity is
below the scene's threshold (`[analysis] pause_threshold_um_per_s`). The exact run
(`jaxad.step`'s reducers) counts windows with the hard indicator v < threshold; the smoothed,
differentiable run (`jaxad.differentiable`) replaces it by σ((threshold − v)/s) of width s, so
that the paused fraction has a gradient. Units: µm, s.
"""

import jax
import jax.numpy as jnp


def window_velocity_um_per_s(distance_um: jax.Array, window_s: float) -> jax.Array:
    """The velocity (µm/s) of a window in which the cell moved `distance_um` (µm) in
    `window_s` (s)."""
    return distance_um / window_s


def pause_indicator(window_velocity: jax.Array, threshold_um_per_s: float,
           smoothing_um_per_s: float | jax.Array | None = None) -> jax.Array:
    """Whether a window of velocity `window_velocity` (µm/s) is paused.

    Arguments: `threshold_um_per_s`, the pause threshold (µm/s); `smoothing_um_per_s`, None for
    the hard indicator, or the width s (µm/s) of the smoothed one.

    Returns: bool `window_velocity < threshold_um_per_s` (hard), or the float
    σ((threshold − v)/s) in (0, 1) (smoothed), with the shape of `window_velocity`."""
    if smoothing_um_per_s is None:
        return window_velocity < threshold_um_per_s
    return jax.nn.sigmoid((threshold_um_per_s - window_velocity) / smoothing_um_per_s)


def paused_fraction(window_velocities: jax.Array, threshold_um_per_s: float,
                    smoothing_um_per_s: float | jax.Array) -> jax.Array:
    """The smoothed paused fraction: the mean of `pause_indicator` over the closed windows'
    velocities (µm/s, shape (windows,)); zero for a run with no closed window."""
    if window_velocities.shape[0] == 0:
        return jnp.zeros((), window_velocities.dtype)
    return jnp.mean(pause_indicator(window_velocities, threshold_um_per_s, smoothing_um_per_s))
