"""Compiled kernels for the per-step hot paths (numba), behind the numpy signatures.

Profiling the kinematic backend at N = 150 showed the RAB line-of-sight test, the ray casts
and the neighbour searches dominating, at about 6 ms per control step in numpy: each is a
loop over pairs times candidate blockers, where numpy pays for large temporaries and many
small calls. These kernels do the same arithmetic in one pass over a uniform cell grid.
``geometry.py`` keeps the numpy versions as the readable reference; tests/test_kernels.py
checks that both give the same answers. If numba is missing, callers fall back to numpy.
"""

from __future__ import annotations

import math

import numpy as np

try:
    import numba

    HAVE_NUMBA = True
    njit = numba.njit(cache=True, nogil=True)
except ImportError:  # pragma: no cover - exercised only without numba
    HAVE_NUMBA = False

    def njit(f):
        return f


@njit
def _cell_grid(x, y, cell):
    """Bucket points into square cells: (order, start, nx, ny, x0, y0)."""
    n = len(x)
    x0 = np.min(x) if n else 0.0
    y0 = np.min(y) if n else 0.0
    nx = int((np.max(x) - x0) / cell) + 1 if n else 1
    ny = int((np.max(y) - y0) / cell) + 1 if n else 1
    ncell = nx * ny
    cid = np.empty(n, np.int64)
    count = np.zeros(ncell + 1, np.int64)
    for i in range(n):
        cx = int((x[i] - x0) / cell)
        cy = int((y[i] - y0) / cell)
        c = cy * nx + cx
        cid[i] = c
        count[c + 1] += 1
    for c in range(ncell):
        count[c + 1] += count[c]
    start = count.copy()
    order = np.empty(n, np.int64)
    fill = count[:-1].copy()
    for i in range(n):
        c = cid[i]
        order[fill[c]] = i
        fill[c] += 1
    return order, start, nx, ny, x0, y0


@njit
def _scan(x, y, r2, cell, order, start, nx, ny, x0, y0, counts, indices, dist, write):
    """One pass over the grid: count neighbours (write False) or fill them (write True)."""
    n = len(x)
    for i in range(n):
        cx = int((x[i] - x0) / cell)
        cy = int((y[i] - y0) / cell)
        k = counts[i]
        for gy in range(max(cy - 1, 0), min(cy + 2, ny)):
            for gx in range(max(cx - 1, 0), min(cx + 2, nx)):
                c = gy * nx + gx
                for s in range(start[c], start[c + 1]):
                    j = order[s]
                    dx = x[j] - x[i]
                    dy = y[j] - y[i]
                    d2 = dx * dx + dy * dy
                    if d2 < r2 and j != i:
                        if write:
                            indices[k] = j
                            dist[k] = math.sqrt(d2)
                        k += 1
        if not write:
            counts[i + 1] = k - counts[i]


@njit
def neighbours_csr(x, y, r, sort_rows=True):
    """All ordered pairs with centre distance < r, as CSR (indptr, indices, dist); with
    ``sort_rows`` each row is sorted by neighbour id (otherwise in grid order)."""
    n = len(x)
    cell = max(r, 1e-9)
    if n:  # keep the grid small when points are spread far apart
        ext = max(np.max(x) - np.min(x), np.max(y) - np.min(y))
        cell = max(cell, ext / 2048.0)
    order, start, nx, ny, x0, y0 = _cell_grid(x, y, cell)
    r2 = r * r
    counts = np.zeros(n + 1, np.int64)
    empty_i = np.empty(0, np.int64)
    empty_d = np.empty(0, np.float64)
    _scan(x, y, r2, cell, order, start, nx, ny, x0, y0, counts, empty_i, empty_d, False)
    for i in range(n):
        counts[i + 1] += counts[i]
    indices = np.empty(counts[n], np.int64)
    dist = np.empty(counts[n], np.float64)
    _scan(x, y, r2, cell, order, start, nx, ny, x0, y0, counts, indices, dist, True)
    # Sort each row by neighbour id (insertion sort: rows are short).
    for i in range(n if sort_rows else 0):
        a, b = counts[i], counts[i + 1]
        for p in range(a + 1, b):
            kj = indices[p]
            kd = dist[p]
            q = p - 1
            while q >= a and indices[q] > kj:
                indices[q + 1] = indices[q]
                dist[q + 1] = dist[q]
                q -= 1
            indices[q + 1] = kj
            dist[q + 1] = kd
    return counts, indices, dist


@njit
def _ray_box_t(ox, oy, ux, uy, bx, by, hx, hy):
    """Slab test, one ray and one box: distance or inf (origin inside: exit distance)."""
    tn = -np.inf
    tf = np.inf
    for ax in range(2):
        o = ox if ax == 0 else oy
        u = ux if ax == 0 else uy
        lo = (bx - hx) if ax == 0 else (by - hy)
        hi = (bx + hx) if ax == 0 else (by + hy)
        if u == 0.0:
            if o < lo or o > hi:
                return np.inf
        else:
            t1 = (lo - o) / u
            t2 = (hi - o) / u
            if t1 > t2:
                t1, t2 = t2, t1
            tn = max(tn, t1)
            tf = min(tf, t2)
    if tn <= tf and tf >= 0:
        return tn if tn >= 0 else tf
    return np.inf


@njit
def rab_visible(x, y, r, radius, boxes, occlusion):
    """Ordered (receiver, sender) pairs in range (d < r) and in line of sight, sorted by
    (receiver, sender); also their true distances."""
    indptr, idx, dist = neighbours_csr(x, y, r + radius)
    n = len(x)
    m = len(idx)
    keep = np.zeros(m, np.bool_)
    byd = np.empty(m, np.int64)  # CSR positions of each row, ordered by distance
    if occlusion:
        for i in range(n):
            a, b = indptr[i], indptr[i + 1]
            for p in range(a, b):  # insertion sort: rows are short
                v = p
                q = p - 1
                while q >= a and dist[byd[q]] > dist[v]:
                    byd[q + 1] = byd[q]
                    q -= 1
                byd[q + 1] = v
    for i in range(n):
        for p in range(indptr[i], indptr[i + 1]):
            j = idx[p]
            d = dist[p]
            if d >= r:
                continue
            if j < i:
                # Mirror of (j, i), decided when row j was processed: find it in row j.
                lo, hi = indptr[j], indptr[j + 1]
                while lo < hi:
                    mid = (lo + hi) // 2
                    if idx[mid] < i:
                        lo = mid + 1
                    else:
                        hi = mid
                keep[p] = keep[lo]
                continue
            vis = True
            if occlusion:
                ux = (x[j] - x[i]) / max(d, 1e-12)
                uy = (y[j] - y[i]) / max(d, 1e-12)
                # Nearest candidates first: in a crowd they are the likeliest blockers, and
                # nothing farther than d + radius can block.
                for q in byd[indptr[i]:indptr[i + 1]]:
                    if dist[q] >= d + radius:
                        break
                    k = idx[q]
                    if k == j:
                        continue
                    rx = x[k] - x[i]
                    ry = y[k] - y[i]
                    proj = rx * ux + ry * uy
                    perp = rx * uy - ry * ux
                    if abs(perp) < radius and proj > 0 and proj < d:
                        vis = False
                        break
                if vis:
                    for b in range(len(boxes)):
                        t = _ray_box_t(x[i], y[i], ux, uy, boxes[b, 0], boxes[b, 1],
                                       boxes[b, 2], boxes[b, 3])
                        if t < d:
                            vis = False
                            break
            keep[p] = vis
    count = 0
    for p in range(m):
        if keep[p]:
            count += 1
    ri = np.empty(count, np.int64)
    rj = np.empty(count, np.int64)
    rd = np.empty(count, np.float64)
    c = 0
    for i in range(n):
        for p in range(indptr[i], indptr[i + 1]):
            if keep[p]:
                ri[c] = i
                rj[c] = idx[p]
                rd[c] = dist[p]
                c += 1
    return ri, rj, rd


@njit
def proximity_rays(x, y, yaw, angles, radius, max_range, boxes):
    """Analytic ring rays (N, R): distance from the body surface to the first disc or box,
    inf where nothing lies within ``max_range`` (same semantics as geometry.proximity)."""
    n = len(x)
    nr = len(angles)
    out = np.full((n, nr), np.inf)
    indptr, idx, dist = neighbours_csr(x, y, 2 * radius + max_range, False)
    r2 = radius * radius
    for i in range(n):
        near_box = np.zeros(len(boxes), np.bool_)
        any_box = False
        for b in range(len(boxes)):
            gx = max(abs(x[i] - boxes[b, 0]) - boxes[b, 2], 0.0)
            gy = max(abs(y[i] - boxes[b, 1]) - boxes[b, 3], 0.0)
            if math.sqrt(gx * gx + gy * gy) < radius + max_range:
                near_box[b] = True
                any_box = True
        if indptr[i] == indptr[i + 1] and not any_box:
            continue
        for a in range(nr):
            th = yaw[i] + angles[a]
            ux = math.cos(th)
            uy = math.sin(th)
            ox = x[i] + radius * ux
            oy = y[i] + radius * uy
            best = np.inf
            for p in range(indptr[i], indptr[i + 1]):
                j = idx[p]
                fx = ox - x[j]
                fy = oy - y[j]
                bb = fx * ux + fy * uy
                cc = fx * fx + fy * fy - r2
                disc = bb * bb - cc
                if disc < 0:
                    continue
                sq = math.sqrt(disc)
                t = -bb - sq
                if t < 0:
                    t = -bb + sq
                if t >= 0 and t < best:
                    best = t
            if any_box:
                for b in range(len(boxes)):
                    if near_box[b]:
                        t = _ray_box_t(ox, oy, ux, uy, boxes[b, 0], boxes[b, 1], boxes[b, 2],
                                       boxes[b, 3])
                        if t < best:
                            best = t
            if best < max_range:
                out[i, a] = best
    return out


@njit
def true_density(x, y, h):
    """SPH density from true distances to all robots within 2h (M4 kernel); (N,)."""
    indptr, idx, dist = neighbours_csr(x, y, 2 * h, False)
    n = len(x)
    sigma = 10.0 / (7.0 * math.pi * h * h)
    rho = np.zeros(n)
    for i in range(n):
        s = 0.0
        for p in range(indptr[i], indptr[i + 1]):
            q = dist[p] / h
            if q < 1.0:
                s += 0.25 * (2.0 - q) ** 3 - (1.0 - q) ** 3
            elif q < 2.0:
                s += 0.25 * (2.0 - q) ** 3
        rho[i] = sigma * s
    return rho


@njit
def link_components(links):
    """Connected components of the undirected graph of selected links (N, K), -1 ignored:
    (count, size of the largest)."""
    n = links.shape[0]
    parent = np.arange(n)
    for i in range(n):
        for kk in range(links.shape[1]):
            j = links[i, kk]
            if j < 0:
                continue
            a = i
            while parent[a] != a:
                parent[a] = parent[parent[a]]
                a = parent[a]
            b = j
            while parent[b] != b:
                parent[b] = parent[parent[b]]
                b = parent[b]
            if a != b:
                parent[max(a, b)] = min(a, b)
    size = np.zeros(n, np.int64)
    count = 0
    for i in range(n):
        a = i
        while parent[a] != a:
            a = parent[a]
        if size[a] == 0:
            count += 1
        size[a] += 1
    return count, np.max(size) if n else 0



@njit
def pack_messages(i, j, rng, bearing, n):
    """Scatter messages sorted by receiver into padded rows: sender (N, M) (-1 pads),
    range and bearing (N, M)."""
    counts = np.zeros(n, np.int64)
    for p in range(len(i)):
        counts[i[p]] += 1
    m = np.max(counts) if n else 0
    sender = np.full((n, m), -1, np.int64)
    r_out = np.zeros((n, m))
    b_out = np.zeros((n, m))
    fill = np.zeros(n, np.int64)
    for p in range(len(i)):
        a = i[p]
        c = fill[a]
        sender[a, c] = j[p]
        r_out[a, c] = rng[p]
        b_out[a, c] = bearing[p]
        fill[a] += 1
    return sender, r_out, b_out


@njit
def rab_messages(x, y, yaw, i, j, lost, length, incl, azim, n):
    """Noisy range/bearing of the visible pairs (ARGoS recipe), drop the lost ones, and
    pack into padded rows: sender (N, M), range (N, M), bearing (N, M)."""
    p = len(i)
    keep_i = np.empty(p, np.int64)
    keep_j = np.empty(p, np.int64)
    rr = np.empty(p)
    bb = np.empty(p)
    c = 0
    cos_yaw = np.cos(yaw)
    sin_yaw = np.sin(yaw)
    for q in range(p):
        if lost[q]:
            continue
        a, b = i[q], j[q]
        wx = x[b] - x[a]
        wy = y[b] - y[a]
        ca = cos_yaw[a]
        sa = sin_yaw[a]
        dx = ca * wx + sa * wy
        dy = -sa * wx + ca * wy
        si = math.sin(incl[q])
        sx = dx + length[q] * si * math.cos(azim[q])
        sy = dy + length[q] * si * math.sin(azim[q])
        sz = length[q] * math.cos(incl[q])
        keep_i[c] = a
        keep_j[c] = b
        rr[c] = math.sqrt(sx * sx + sy * sy + sz * sz)
        bb[c] = math.atan2(sy, sx)
        c += 1
    return pack_messages(keep_i[:c], keep_j[:c], rr[:c], bb[:c], n)


@njit
def resolve_overlaps(x, y, radius, boxes, tol, max_iter):
    """Same scheme as backends.kinematic.resolve_overlaps (Jacobi passes: all disc pairs
    pushed apart by half their overlap, then discs pushed out of boxes), in place on x, y.
    Returns the number of contacts seen in the first pass."""
    n = len(x)
    contacts = 0
    lim = 2 * radius - tol
    for it in range(max_iter):
        moved = False
        indptr, idx, dist = neighbours_csr(x, y, lim, False)
        px = np.zeros(n)
        py = np.zeros(n)
        for i in range(n):
            for p in range(indptr[i], indptr[i + 1]):
                j = idx[p]
                if j <= i:
                    continue
                d = dist[p]
                if d > 1e-12:
                    nx_ = (x[j] - x[i]) / d
                    ny_ = (y[j] - y[i]) / d
                else:
                    nx_, ny_ = 1.0, 0.0
                h = 0.5 * (2 * radius - d)
                px[i] -= h * nx_
                py[i] -= h * ny_
                px[j] += h * nx_
                py[j] += h * ny_
                moved = True
                if it == 0:
                    contacts += 1
        for i in range(n):
            x[i] += px[i]
            y[i] += py[i]
        bx = np.zeros(n)
        by = np.zeros(n)
        for i in range(n):
            for b in range(len(boxes)):
                lx, hx = boxes[b, 0] - boxes[b, 2], boxes[b, 0] + boxes[b, 2]
                ly, hy = boxes[b, 1] - boxes[b, 3], boxes[b, 1] + boxes[b, 3]
                qx = min(max(x[i], lx), hx)
                qy = min(max(y[i], ly), hy)
                dx = x[i] - qx
                dy = y[i] - qy
                d = math.sqrt(dx * dx + dy * dy)
                if d >= radius - tol:
                    continue
                if d > 1e-12:
                    bx[i] += dx / d * (radius - d)
                    by[i] += dy / d * (radius - d)
                else:  # centre inside the box: leave by the nearest face
                    f0, f1, f2, f3 = x[i] - lx, hx - x[i], y[i] - ly, hy - y[i]
                    f = min(min(f0, f1), min(f2, f3))
                    if f == f0:
                        bx[i] -= f0 + radius
                    elif f == f1:
                        bx[i] += f1 + radius
                    elif f == f2:
                        by[i] -= f2 + radius
                    else:
                        by[i] += f3 + radius
                moved = True
                if it == 0:
                    contacts += 1
        for i in range(n):
            x[i] += bx[i]
            y[i] += by[i]
        if not moved:
            break
    return contacts


@njit
def link_metrics(x, y, links, h, d0):
    """(AWD, AMDE) over the selected links (N, K), -1 ignored; NaN when there is none.
    Same definitions as metrics.awd and metrics.amde (true densities, true distances)."""
    rho = true_density(x, y, h)
    s_w = 0.0
    s_e = 0.0
    count = 0
    for i in range(links.shape[0]):
        for kk in range(links.shape[1]):
            j = links[i, kk]
            if j < 0:
                continue
            d = math.sqrt((x[j] - x[i]) ** 2 + (y[j] - y[i]) ** 2)
            s_w += rho[j] * d
            s_e += abs(d - d0)
            count += 1
    if count == 0:
        return np.nan, np.nan
    return s_w / count, s_e / count
