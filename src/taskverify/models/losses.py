"""The pose-regression loss of the paper's eq. (1), made wrap- and symmetry-aware.

The paper trains the regressor with ``loss = |x_hat - x|^2 + lambda |theta_hat - theta|``.
Taken literally the angle term jumps where theta wraps (pi and -pi are the same angle, and
for an object of symmetry order n so are theta and theta + 2 pi / n). Here:

* **Angle term** ``(1 - cos(n (theta_hat - theta))) / n^2``. It is zero exactly when the
  angles agree modulo the period ``2 pi / n``, smooth everywhere, invariant under
  ``theta -> theta + 2 pi / n``, and, thanks to the ``1 / n^2``, equal to
  ``delta^2 / 2 + O(delta^4)`` for a small error ``delta`` whatever n is, so lambda weighs
  squared radians alike for every class. The regressor predicts the angle as a vector
  ``(c, s) ~ (cos n theta, sin n theta)``; :func:`angle_term_from_vector` is the same term
  on that vector (``|v_hat - (cos n theta, sin n theta)|^2 / (2 n^2)``, equal to
  :func:`angle_term` when ``|v_hat| = 1``, and pulling ``|v_hat|`` to 1 otherwise).
* **Position term** ``|x_hat - x|^2`` measured in units of the box size (x offset divided
  by the box width, y by its height). In pixels the term would weigh a large toolbox 100
  times more than a small peg and would dwarf any angle term; in box units it is
  scale-free and of order 0.01 at the start of training, like the angle term.
* **lambda = 1** (``TrainConfig.angle_weight``) "equalises the errors" (the paper's
  words) at the precision aimed for: a centre error of 3 % of the box (about 2 px on a
  60 px peg) gives 2 x 0.03^2 = 1.8e-3 (both axes), an angle error of 0.05 rad
  (3 degrees) gives 0.05^2 / 2 = 1.25e-3.

All functions take torch tensors, broadcast over leading dimensions and return per-sample
values (``pose_loss`` the batch mean), so that they can be tested alone.
"""

from __future__ import annotations

import torch


def angle_term(theta_hat: torch.Tensor, theta: torch.Tensor, order: torch.Tensor | int = 1):
    """Symmetry-aware angle error ``(1 - cos(n (theta_hat - theta))) / n^2``.

    Parameters
    ----------
    theta_hat, theta : tensor, shape (...), radians
    order : tensor of shape (...) or int
        Symmetry order n >= 1 of each sample's class.

    Returns
    -------
    tensor, shape (...), in [0, 2 / n^2]; ~ delta^2 / 2 for a small error delta.
    """
    n = torch.as_tensor(order, dtype=theta.dtype, device=theta.device)
    return (1.0 - torch.cos(n * (theta_hat - theta))) / n**2


def angle_vector(theta: torch.Tensor, order: torch.Tensor | int = 1) -> torch.Tensor:
    """``(cos n theta, sin n theta)``, shape (..., 2): the angle as a point on the circle."""
    n = torch.as_tensor(order, dtype=theta.dtype, device=theta.device)
    return torch.stack([torch.cos(n * theta), torch.sin(n * theta)], dim=-1)


def angle_from_vector(vec: torch.Tensor, order: torch.Tensor | int = 1) -> torch.Tensor:
    """Inverse of :func:`angle_vector`: ``atan2(s, c) / n``, in ``[-pi / n, pi / n]``."""
    n = torch.as_tensor(order, dtype=vec.dtype, device=vec.device)
    return torch.atan2(vec[..., 1], vec[..., 0]) / n


def angle_term_from_vector(
    vec_hat: torch.Tensor, theta: torch.Tensor, order: torch.Tensor | int = 1
) -> torch.Tensor:
    """:func:`angle_term` on a predicted vector: ``|vec_hat - angle_vector(theta)|^2 / (2 n^2)``.

    Parameters
    ----------
    vec_hat : tensor, shape (..., 2)
        Predicted ``(cos n theta, sin n theta)``; need not have unit length.
    theta : tensor, shape (...), radians
    order : tensor of shape (...) or int

    Returns
    -------
    tensor, shape (...)
    """
    n = torch.as_tensor(order, dtype=theta.dtype, device=theta.device)
    return ((vec_hat - angle_vector(theta, n)) ** 2).sum(-1) / (2.0 * n**2)


def position_term(
    xy_hat: torch.Tensor, xy: torch.Tensor, scale: torch.Tensor | float = 1.0
) -> torch.Tensor:
    """Squared position error ``|(xy_hat - xy) / scale|^2``.

    Parameters
    ----------
    xy_hat, xy : tensor, shape (..., 2), pixels
    scale : tensor of shape (..., 2) or float
        Box (width, height) in pixels to measure in box units; 1 for pixels.

    Returns
    -------
    tensor, shape (...)
    """
    return (((xy_hat - xy) / scale) ** 2).sum(-1)


def pose_loss(
    offset_hat: torch.Tensor,
    offset: torch.Tensor,
    vec_hat: torch.Tensor,
    theta: torch.Tensor,
    order: torch.Tensor | int,
    angle_weight: float = 1.0,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Eq. (1), batch mean: ``|offset_hat - offset|^2 + lambda * angle term``.

    Parameters
    ----------
    offset_hat, offset : tensor, shape (B, 2)
        Centre minus box centre, divided by the box (width, height): the position in box
        units, so the first term is :func:`position_term` in box units.
    vec_hat : tensor, shape (B, 2)
        Predicted angle vector (see :func:`angle_term_from_vector`).
    theta : tensor, shape (B,), radians
    order : tensor of shape (B,) or int
    angle_weight : float
        lambda.

    Returns
    -------
    loss : scalar tensor
    parts : dict with ``position`` and ``angle`` (scalar tensors, batch means, unweighted)
    """
    pos = position_term(offset_hat, offset).mean()
    ang = angle_term_from_vector(vec_hat, theta, order).mean()
    return pos + angle_weight * ang, {"position": pos.detach(), "angle": ang.detach()}
