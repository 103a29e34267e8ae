"""Pictures of designs (optional: needs matplotlib, ``pip install .[plot]``).

One figure per machine, in the base frame (m): the Cartesian workspace,
the lambda = bound contours, the parallel and serial singularity curves,
the inscribed work area with its workpiece frame, the mechanism in one
configuration and the best-conditioned (isotropic) point.  No ROS import;
matplotlib is imported only here, with the non-interactive Agg backend.
"""

from __future__ import annotations

import math
import os

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from pkm_control import design, kinematics as kin  # noqa: E402
from pkm_control.design import preset_design  # noqa: E402

__all__ = ['plot_design', 'plot_preset', 'plot_sweep']


def _draw(ax, geom, work_area, lambda_min, lambda_max, title, configuration=None):
    env = design.envelope(geom)
    pad = 0.25 * max(env.width, env.height)
    x_lo, x_hi = env.x_min - pad, env.x_max + pad
    y_lo, y_hi = env.y_min - pad, env.y_max + pad
    n = 500
    xs = np.linspace(x_lo, x_hi, n)
    ys = np.linspace(y_lo, y_hi, n)
    gx, gy = np.meshgrid(xs, ys)
    ev = kin.evaluate(geom, np.stack([gx.ravel(), gy.ravel()], 1))
    has_ik = ev.status != kin.PointStatus.NO_IK_SOLUTION
    lam1 = np.where(has_ik, ev.lambda1, np.nan).reshape(n, n)
    lam2 = np.where(has_ik, ev.lambda2, np.nan).reshape(n, n)
    det_a = np.where(has_ik, ev.det_a, np.nan).reshape(n, n)
    # Velocity amplification bounds, over the whole plane (working mode).
    # Drawn a hair inside the bound: on biglide2 lambda1 touches lambda_max
    # along a whole line (rho1 = rho2) without crossing it, and a contour
    # exactly at the maximum would not show.
    with np.errstate(invalid='ignore'):
        ax.contour(gx, gy, np.log(np.clip(lam1, 1e-6, 1e6) / lambda_max), levels=[-1e-7],
                   colors='tab:orange', linewidths=1.0, linestyles='--')
        ax.contour(gx, gy, np.log(np.clip(lam2, 1e-6, 1e6) / lambda_min), levels=[1e-7],
                   colors='tab:purple', linewidths=1.0, linestyles='--')
        ax.contour(gx, gy, det_a, levels=[0.0], colors='tab:red', linewidths=1.2)
    # Where a bound is met along a curve rather than crossed (biglide2's
    # lambda1 = lambda_max on rho1 = rho2): the DK image of such configurations.
    t = np.linspace(0.0, geom.joint_range, 161)
    r1, r2 = np.meshgrid(t, t, indexing='ij')
    box = np.stack([r1.ravel(), r2.ravel()], 1)
    b1, b2, valid = design.amplification_at_joints(geom, box)
    for values, bound, colour in ((b1, lambda_max, 'tab:orange'), (b2, lambda_min, 'tab:purple')):
        on_bound = valid & (np.abs(values / bound - 1.0) < 1e-9)
        if on_bound.sum() > 3:
            pts, _ = kin.direct_kinematics(geom, box[on_bound])
            ax.plot(pts[:, 0], pts[:, 1], '.', color=colour, ms=2.5)
    # Serial singularities: a strut perpendicular to its rail, i.e. the lines
    # at distance L from each rail line, where the IK roots vanish.
    u = kin.rail_directions(geom)
    origins = np.array([[0.0, 0.0], [geom.base_length, 0.0]])
    far = 3.0 * max(x_hi - x_lo, y_hi - y_lo)
    for i in range(2):
        normal = np.array([-u[i][1], u[i][0]])
        for side in (1.0, -1.0):
            base = origins[i] + side * geom.strut_length * normal
            seg = np.array([base - far * u[i], base + far * u[i]])
            ax.plot(seg[:, 0], seg[:, 1], color='tab:green', lw=1.0, ls=':')
    boundary = design.workspace_boundary(geom, 256)
    closed = np.vstack([boundary, boundary[:1]])
    ax.fill(closed[:, 0], closed[:, 1], color='tab:blue', alpha=0.12)
    ax.plot(closed[:, 0], closed[:, 1], color='tab:blue', lw=1.5)
    corners = np.vstack([work_area.corners_base(), work_area.corners_base()[:1]])
    ax.plot(corners[:, 0], corners[:, 1], color='k', lw=1.6)
    origin = work_area.origin
    axis = 0.25 * min(work_area.width, work_area.height)
    rot = work_area.rotation
    ax.annotate('', origin + axis * rot[:, 0], origin,
                arrowprops=dict(arrowstyle='->', color='k', lw=1.2))
    ax.annotate('', origin + axis * rot[:, 1], origin,
                arrowprops=dict(arrowstyle='->', color='k', lw=1.2))
    ax.text(*(origin + 1.15 * axis * rot[:, 0]), r'$x_w$', fontsize=8)
    ax.text(*(origin + 1.15 * axis * rot[:, 1]), r'$y_w$', fontsize=8)
    # The mechanism in one configuration: rails, sliders, struts.
    rho = np.array(configuration if configuration is not None
                   else [0.35 * geom.joint_range, 0.6 * geom.joint_range])
    point, _ = kin.direct_kinematics(geom, rho)
    c, d = kin.slider_positions(geom, rho)
    for i in range(2):
        end = origins[i] + geom.joint_range * u[i]
        ax.plot([origins[i][0], end[0]], [origins[i][1], end[1]], color='0.3', lw=4,
                solid_capstyle='butt', alpha=0.6)
    ax.plot([c[0], point[0], d[0]], [c[1], point[1], d[1]], color='tab:brown', lw=2)
    ax.plot([c[0], d[0]], [c[1], d[1]], 's', color='tab:brown', ms=6)
    ax.plot(point[0], point[1], 'o', color='tab:brown', ms=5)
    for label, p in (('A', origins[0]), ('B', origins[1]),
                     ("C'", origins[0] + geom.joint_range * u[0]),
                     ("D'", origins[1] + geom.joint_range * u[1]),
                     ('C', c), ('D', d), ('P', point)):
        ax.annotate(label, p, textcoords='offset points', xytext=(4, 4), fontsize=8)
    iso_p, _, iso1, iso2 = design.isotropic_point(geom)
    ax.plot(iso_p[0], iso_p[1], '*', color='gold', mec='k', ms=12)
    isotropic = abs(iso1 - 1.0) < 1e-6 and abs(iso2 - 1.0) < 1e-6
    iso_name = 'isotropic point' if isotropic else 'point closest to isotropic'
    handles = [
        plt.Line2D([], [], color='tab:blue', lw=1.5, label='workspace (joint box image)'),
        plt.Line2D([], [], color='k', lw=1.6,
                   label=f'work area {work_area.width:.3f} x {work_area.height:.3f} m '
                         f'at {math.degrees(work_area.angle):.1f} deg'),
        plt.Line2D([], [], color='tab:orange', ls='--', label=f'lambda1 = {lambda_max:g}'),
        plt.Line2D([], [], color='tab:purple', ls='--',
                   label=f'lambda2 = {lambda_min:.3g}'),
        plt.Line2D([], [], color='tab:red', label='parallel singularity (det A = 0)'),
        plt.Line2D([], [], color='tab:green', ls=':', label='serial singularity (det B = 0)'),
        plt.Line2D([], [], color='tab:brown', lw=2, marker='s', label='mechanism'),
        plt.Line2D([], [], color='gold', marker='*', mec='k', ls='', ms=10,
                   label=f'{iso_name} (lambda {iso1:.2f}, {iso2:.2f})'),
    ]
    ax.legend(handles=handles, loc='upper left', bbox_to_anchor=(1.01, 1.0), fontsize=8,
              frameon=False)
    ax.set_xlim(x_lo, x_hi)
    ax.set_ylim(y_lo, y_hi)
    ax.set_aspect('equal')
    ax.set_xlabel('x (m), base frame')
    ax.set_ylabel('y (m)')
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.set_title(title, fontsize=10)


def plot_design(result, path, title='design'):
    """Draw a :class:`~pkm_control.design.DesignResult` to a PNG file; returns the path."""
    g = result.geometry
    full_title = (f'{title}: alpha = ({math.degrees(g.alpha1):.1f}, '
                  f'{math.degrees(g.alpha2):.1f}) deg, L0 = {g.base_length:.3f} m, '
                  f'L = {g.strut_length:.3f} m, Drho = {g.joint_range:.3f} m, '
                  f'envelope {result.envelope.area:.2f} m^2')
    fig, ax = plt.subplots(figsize=(10, 6.5))
    _draw(ax, g, result.work_area, result.lambda_min, result.lambda_max, full_title)
    fig.tight_layout()
    fig.savefig(path, dpi=110, bbox_inches='tight')
    plt.close(fig)
    return path


def plot_preset(name, output_dir='.', shape='rectangle'):
    """Draw one of the paper's machines (1 m^2 work area) to <output_dir>/<name>.png."""
    os.makedirs(output_dir, exist_ok=True)
    suffix = '' if shape == 'rectangle' else '_square'
    path = os.path.join(output_dir, f'{name}{suffix}.png')
    return plot_design(preset_design(name, shape), path, title=name)


def plot_sweep(results, path):
    """Envelope over the rail angles: symmetric sweep curve and grid map."""
    kinds = [k for k in ('symmetric', 'grid') if results.get(k)]
    fig, axes = plt.subplots(1, len(kinds), figsize=(6 * len(kinds), 4.5), squeeze=False)
    for ax, kind in zip(axes[0], kinds):
        points = results[kind]
        if kind == 'symmetric':
            a1 = [math.degrees(p.alpha1) for p in points]
            ax.semilogy(a1, [p.envelope_area for p in points], 'o-', ms=3)
            ax.set_xlabel('alpha1 (deg), alpha2 = 180 - alpha1')
            ax.set_ylabel('envelope (m^2) for the target work area')
            best = min(points, key=lambda p: p.envelope_area)
            ax.plot(math.degrees(best.alpha1), best.envelope_area, '*', color='gold',
                    mec='k', ms=14)
        else:
            a1 = np.array([math.degrees(p.alpha1) for p in points])
            a2 = np.array([math.degrees(p.alpha2) for p in points])
            env = np.array([p.envelope_area for p in points])
            # Colour range: the most compact design to ten times its envelope.
            lo = math.log10(env.min())
            style = dict(c=np.log10(env), cmap='viridis', s=40, vmin=lo, vmax=lo + 1.0)
            sc = ax.scatter(a1, a2, **style)
            # The mirror image (pi - alpha2, pi - alpha1) has the same envelope.
            ax.scatter(180 - a2, 180 - a1, marker='s', alpha=0.5, **style)
            fig.colorbar(sc, ax=ax, label='log10 envelope (m^2)')
            best = points[int(np.argmin(env))]
            ax.plot(math.degrees(best.alpha1), math.degrees(best.alpha2), '*',
                    color='gold', mec='k', ms=16)
            ax.set_xlabel('alpha1 (deg)')
            ax.set_ylabel('alpha2 (deg)')
            ax.set_aspect('equal')
        ax.set_title(f'{kind} sweep', fontsize=10)
        ax.grid(True, lw=0.3, alpha=0.5)
    fig.tight_layout()
    fig.savefig(path, dpi=110, bbox_inches='tight')
    plt.close(fig)
    return path
