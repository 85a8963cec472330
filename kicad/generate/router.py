"""A small deterministic two-layer grid router (A*), enough for the reading board.

Why a grid with "claims": every piece of copper claims the cells around it where another
net's track centre (``tclaim``) or via centre (``vclaim``) would break the clearance rules.
A cell is usable by net n when its claim is 0 (free) or n; -1 means blocked for everyone.
With orthogonal moves on a 0.25 mm grid, 0.2 mm tracks and 0.15 mm clearance, two tracks
one diagonal cell apart are 0.354 mm centre to centre: legal. F.Cu prefers horizontal
runs, B.Cu vertical runs, vias cost extra, and nets that fail are routed first on the next
pass (a simple rip-up-everything-and-reorder loop). No KiCad import: numpy and heapq only.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Rules:
    pitch: float = 0.25
    track: float = 0.2
    clearance: float = 0.15
    via: float = 0.6
    via_drill: float = 0.3
    hole_to_hole: float = 0.5
    edge: float = 0.3
    hole_clearance: float = 0.25
    margin: float = 0.02
    via_cost: int = 14
    wrong_way_cost: int = 2


@dataclass
class Pad:
    net: int
    rect: tuple[float, float, float, float]  # x1, y1, x2, y2 (mm, axis aligned)
    layers: tuple[int, ...]  # 0 = F.Cu, 1 = B.Cu
    round: bool = False  # a circular pad inscribed in rect: only cells inside the circle reach its copper


@dataclass
class Result:
    tracks: list[tuple[int, int, tuple[float, float], tuple[float, float]]] = field(default_factory=list)
    vias: list[tuple[int, tuple[float, float]]] = field(default_factory=list)
    failed: list[int] = field(default_factory=list)


def _disk(radius: float, pitch: float) -> np.ndarray:
    k = int(np.ceil(radius / pitch))
    yy, xx = np.mgrid[-k : k + 1, -k : k + 1]
    return (np.hypot(xx, yy) * pitch) < radius


class GridRouter:
    def __init__(self, x0: float, y0: float, width: float, height: float, rules: Rules | None = None) -> None:
        self.r = rules or Rules()
        self.x0, self.y0 = x0, y0
        self.nx = int(round(width / self.r.pitch)) + 1
        self.ny = int(round(height / self.r.pitch)) + 1
        self.tclaim = np.zeros((2, self.ny, self.nx), np.int32)
        self.vclaim = np.zeros((2, self.ny, self.nx), np.int32)
        self.pads: list[Pad] = []
        r = self.r
        half = r.track / 2
        self.d_tt = _disk(r.track + r.clearance + r.margin, r.pitch)
        self.d_tv = _disk(half + r.clearance + r.via / 2 + r.margin, r.pitch)
        self.d_vv = _disk(max(r.via + r.clearance, r.via_drill + r.hole_to_hole) + r.margin, r.pitch)
        xs = x0 + np.arange(self.nx) * r.pitch
        ys = y0 + np.arange(self.ny) * r.pitch
        self.gx, self.gy = np.meshgrid(xs, ys)
        edge_dist = np.minimum.reduce([self.gx - x0, x0 + width - self.gx, self.gy - y0, y0 + height - self.gy])
        for layer in (0, 1):
            self.tclaim[layer][edge_dist < r.edge + half + r.margin] = -1
            self.vclaim[layer][edge_dist < r.edge + r.via / 2 + r.margin] = -1

    # --- geometry helpers -------------------------------------------------------------------
    def cell(self, x: float, y: float) -> tuple[int, int]:
        return int(round((x - self.x0) / self.r.pitch)), int(round((y - self.y0) / self.r.pitch))

    def xy(self, ix: int, iy: int) -> tuple[float, float]:
        return self.x0 + ix * self.r.pitch, self.y0 + iy * self.r.pitch

    def _rect_dist(self, rect: tuple[float, float, float, float]) -> np.ndarray:
        x1, y1, x2, y2 = rect
        dx = np.maximum.reduce([x1 - self.gx, np.zeros_like(self.gx), self.gx - x2])
        dy = np.maximum.reduce([y1 - self.gy, np.zeros_like(self.gy), self.gy - y2])
        return np.hypot(dx, dy)

    @staticmethod
    def _claim(arr: np.ndarray, mask: np.ndarray, net: int) -> None:
        free = mask & (arr == 0)
        other = mask & (arr != 0) & (arr != net)
        arr[free] = net
        arr[other] = -1

    def _claim_disk(self, arr: np.ndarray, ix: int, iy: int, disk: np.ndarray, net: int) -> None:
        k = disk.shape[0] // 2
        y0, y1 = max(iy - k, 0), min(iy + k + 1, self.ny)
        x0, x1 = max(ix - k, 0), min(ix + k + 1, self.nx)
        sub = arr[y0:y1, x0:x1]
        mask = disk[y0 - iy + k : y1 - iy + k, x0 - ix + k : x1 - ix + k]
        self._claim(sub, mask, net)

    # --- obstacles ----------------------------------------------------------------------------
    def add_hole(self, x: float, y: float, diameter: float) -> None:
        """An unplated hole: keep copper hole_clearance away and vias hole_to_hole away."""
        r = self.r
        d = np.hypot(self.gx - x, self.gy - y)
        for layer in (0, 1):
            self.tclaim[layer][d < diameter / 2 + r.hole_clearance + r.track / 2 + r.margin] = -1
            reach = max(diameter / 2 + r.hole_clearance + r.via / 2, diameter / 2 + r.hole_to_hole + r.via_drill / 2)
            self.vclaim[layer][d < reach + r.margin] = -1

    def add_pad(self, pad: Pad) -> int:
        r = self.r
        d = self._rect_dist(pad.rect)
        net = pad.net if pad.net > 0 else -1
        for layer in pad.layers:
            self._claim(self.tclaim[layer], d < r.clearance + r.track / 2 + r.margin, net)
            self.vclaim[layer][d < r.clearance + r.via / 2 + r.margin] = -1  # also: no via in pad
        self.pads.append(pad)
        return len(self.pads) - 1

    def pad_nodes(self, pad_id: int) -> list[int]:
        pad = self.pads[pad_id]
        x1, y1, x2, y2 = pad.rect
        eps = 0.01
        inside = (self.gx > x1 + eps) & (self.gx < x2 - eps) & (self.gy > y1 + eps) & (self.gy < y2 - eps)
        if pad.round:
            inside &= np.hypot(self.gx - (x1 + x2) / 2, self.gy - (y1 + y2) / 2) < (x2 - x1) / 2 - eps
        nodes = []
        for layer in pad.layers:
            ok = inside & (self.tclaim[layer] == pad.net)
            nodes += [layer * self.nx * self.ny + int(i) for i in np.flatnonzero(ok)]
        return nodes

    # --- search --------------------------------------------------------------------------------
    def _search(self, net: int, sources: set[int], targets: set[int]) -> list[int] | None:
        r = self.r
        nx, n_layer = self.nx, self.nx * self.ny
        free_t = ((self.tclaim == 0) | (self.tclaim == net)).ravel().tolist()
        vc = (self.vclaim == 0) | (self.vclaim == net)
        free_v = (vc[0] & vc[1]).ravel().tolist()
        txy = [((t % n_layer) % nx, (t % n_layer) // nx) for t in targets]
        bx1, bx2 = min(p[0] for p in txy), max(p[0] for p in txy)
        by1, by2 = min(p[1] for p in txy), max(p[1] for p in txy)

        def h(node: int) -> int:
            c = node % n_layer
            x, y = c % nx, c // nx
            return max(bx1 - x, 0, x - bx2) + max(by1 - y, 0, y - by2)

        best = {s: 0 for s in sources}
        parent: dict[int, int] = {}
        heap = [(h(s), 0, s) for s in sources]
        heapq.heapify(heap)
        while heap:
            _, g, node = heapq.heappop(heap)
            if g > best.get(node, 1 << 30):
                continue
            if node in targets:
                path = [node]
                while path[-1] in parent:
                    path.append(parent[path[-1]])
                return path[::-1]
            layer, c = divmod(node, n_layer)
            x, y = c % nx, c // nx
            steps = []
            horiz = 1 if layer == 0 else r.wrong_way_cost
            vert = r.wrong_way_cost if layer == 0 else 1
            if x > 0:
                steps.append((node - 1, horiz))
            if x < nx - 1:
                steps.append((node + 1, horiz))
            if y > 0:
                steps.append((node - nx, vert))
            if y < self.ny - 1:
                steps.append((node + nx, vert))
            if free_v[c]:
                steps.append(((1 - layer) * n_layer + c, r.via_cost))
            for nb, cost in steps:
                if not free_t[nb]:
                    continue
                if cost == r.via_cost and not free_v[nb % n_layer]:
                    continue
                ng = g + cost
                if ng < best.get(nb, 1 << 30):
                    best[nb] = ng
                    parent[nb] = node
                    heapq.heappush(heap, (ng + h(nb), ng, nb))
        return None

    def _commit(self, net: int, path: list[int], out: Result) -> None:
        n_layer = self.nx * self.ny
        prev = None
        for node in path:
            layer, c = divmod(node, n_layer)
            ix, iy = c % self.nx, c // self.nx
            if prev is not None:
                pl, pc = divmod(prev, n_layer)
                if pl != layer:
                    out.vias.append((net, self.xy(ix, iy)))
                    for lay in (0, 1):
                        self._claim_disk(self.tclaim[lay], ix, iy, self.d_tv, net)
                        self._claim_disk(self.vclaim[lay], ix, iy, self.d_vv, net)
                else:
                    out.tracks.append((net, layer, self.xy(pc % self.nx, pc // self.nx), self.xy(ix, iy)))
            self._claim_disk(self.tclaim[layer], ix, iy, self.d_tt, net)
            self._claim_disk(self.vclaim[layer], ix, iy, self.d_tv, net)
            prev = node

    def route_net(self, net: int, pad_ids: list[int], out: Result) -> bool:
        """Connect the pads one by one, each to the nearest part of the tree built so far."""
        groups = {pid: set(self.pad_nodes(pid)) for pid in pad_ids}
        if any(not g for g in groups.values()):
            return False
        centre = {pid: ((self.pads[pid].rect[0] + self.pads[pid].rect[2]) / 2,
                        (self.pads[pid].rect[1] + self.pads[pid].rect[3]) / 2) for pid in pad_ids}
        todo = list(pad_ids)
        first = todo.pop(0)
        tree = set(groups[first])
        done = [first]
        while todo:
            nxt = min(todo, key=lambda p: min(abs(centre[p][0] - centre[d][0]) + abs(centre[p][1] - centre[d][1])
                                              for d in done))
            todo.remove(nxt)
            if groups[nxt] & tree:
                done.append(nxt)
                continue
            path = self._search(net, tree, groups[nxt])
            if path is None:
                return False
            self._commit(net, path, out)
            tree |= set(path) | groups[nxt]
            done.append(nxt)
        return True


def merge_collinear(tracks: list[tuple[int, int, tuple[float, float], tuple[float, float]]]):
    """Join consecutive grid steps that continue in the same direction into one segment."""
    merged: list[list] = []
    for net, layer, a, b in tracks:
        if merged:
            n2, l2, a2, b2 = merged[-1]
            same_dir = (abs((b2[0] - a2[0]) * (b[1] - a[1]) - (b2[1] - a2[1]) * (b[0] - a[0])) < 1e-9)
            if n2 == net and l2 == layer and b2 == a and same_dir:
                merged[-1][3] = b
                continue
        merged.append([net, layer, a, b])
    return [tuple(m) for m in merged]


def route_all(router_factory, nets: dict[int, list[int]], order: list[int], passes: int = 40,
              log=print) -> tuple[Result, GridRouter]:
    """Route every net; on failure, restart with the failed nets first. ``router_factory`` builds a fresh grid."""
    for attempt in range(passes):
        router = router_factory()
        out = Result()
        for net in order:
            if not router.route_net(net, nets[net], out):
                out.failed.append(net)
        log(f"pass {attempt + 1}: {len(order) - len(out.failed)}/{len(order)} nets routed")
        if not out.failed:
            return out, router
        order = out.failed + [n for n in order if n not in out.failed]
    return out, router
