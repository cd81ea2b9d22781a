"""Plain-text reports of a fitted model, for the command line."""

from __future__ import annotations

from costmap_learning.model.records import PlacementModel

__all__ = ["fit_report_lines", "inspect_lines"]


def fit_report_lines(model: PlacementModel) -> list[str]:
    """One line per group: the fitted object types with their component counts, and those left out."""
    cfg = model.fit_config
    how = {
        "thesis": f"k = {cfg.k_min}..{cfg.k_max} by silhouette",
        "regularised": f"k = 1..{cfg.k_max} by BIC, floors and backgrounds by inner cross-validation",
    }.get(cfg.method, "")
    lines = [
        f"fitted {len(model.groups)} group(s) (method {cfg.method}{', ' + how if how else ''}, "
        f"minimum_sample_size {cfg.minimum_sample_size}, random_state {cfg.random_state})"
    ]
    for key, group in model.groups.items():
        fitted = ", ".join(f"{t} k={it.destination.n_components}" for t, it in group.items.items())
        lines.append(f"  {' / '.join(key)}: {fitted or 'nothing fitted'}")
        for otype, n in group.left_out.items():
            lines.append(f"    left out {otype}: {n} row(s) < {cfg.minimum_sample_size}")
        for otype, it in group.items.items():
            if not it.destination.converged or not it.storage.converged:
                lines.append(f"    warning: the mixture of {otype} did not converge")
    return lines


def inspect_lines(model: PlacementModel) -> list[str]:
    """One table per (kitchen, human, table, context): per object type its samples, components and more."""
    lines = [f"model of {model.source} (data sha256 {model.data_sha256[:12]})"]
    for key, group in model.groups.items():
        lines.append("")
        lines.append(f"== kitchen {key[0]} / human {key[1]} / table {key[2]} / context {key[3]} ==")
        lines.append(
            f"{'object type':<32}{'samples':>8}{'k':>4}  {'storage location':<32}{'destination':<16}{'relations':>9}"
        )
        for otype, item in group.items.items():
            n_rel = sum(1 for (a, b) in group.relations if a == otype)
            lines.append(
                f"{otype:<32}{item.n_samples:>8}{item.destination.n_components:>4}  "
                f"{item.storage_location:<32}{item.destination_location:<16}{n_rel:>9}"
            )
            d = item.destination
            for j in range(d.n_components):
                lines.append(
                    f"    #{j}  mean ({d.means[j, 0]:+.3f}, {d.means[j, 1]:+.3f})  weight {d.weights[j]:.3f}  "
                    f"yaw mean {d.orientation_means[j]:+.3f} rad  variance {d.orientation_variances[j]:.4f} rad²"
                )
        for otype, n in group.left_out.items():
            lines.append(f"{otype:<32}{n:>8}   -  left out: fewer than {model.fit_config.minimum_sample_size} rows")
        if group.seats is not None:
            lines.append(
                f"seats (place_settings; component #s of a setting type is seat s; anchor {group.seats.anchor}):"
            )
            for s, seat in enumerate(group.seats.seats):
                lines.append(
                    f"    seat {s}  origin ({seat.x:+.3f}, {seat.y:+.3f})  edge {seat.side:<5}  facing "
                    f"{seat.facing:+.3f} rad  settings {seat.n_settings}  weight {seat.weight:.3f}"
                )
    return lines
