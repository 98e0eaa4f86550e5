#!/usr/bin/python3
"""Writes the bundled generator polyhedra of carpus to data/generators/ as OBJ files.

Each file is an oriented 2-manifold polygon mesh with counter-clockwise faces seen from outside,
in millimetres:
  cube.obj        genus 0, 6 quads, 20 mm edge
  genus1.obj      genus 1, a ring of 8 voxels (10 mm) around a hole, quads
  genus2.obj      genus 2, a 5 x 3 slab of voxels (10 mm) with two holes, quads
  tube.obj        hexagonal tube (radius 10 mm, 3 rings over 30 mm) closed by a hexagon cap at
                  z = 0 and open at the top: one boundary loop
  octahedron.obj  genus 0, 8 triangles, vertices at 10 mm from the centre
Run from anywhere: /usr/bin/python3 scripts/make_generators.py [OUTPUT_DIR]
"""
import math
import os
import sys


def voxel_surface(cells, size):
    """Boundary quads of a union of unit voxels, outward and counter-clockwise."""
    filled = set(cells)
    ids = {}
    vertices = []
    faces = []

    def vertex(p):
        if p not in ids:
            ids[p] = len(vertices)
            vertices.append(tuple(size * c for c in p))
        return ids[p]

    for c in cells:
        for axis in range(3):
            for direction in (-1, 1):
                nb = list(c)
                nb[axis] += direction
                if tuple(nb) in filled:
                    continue
                a, b = (axis + 1) % 3, (axis + 2) % 3
                o = list(c)
                if direction > 0:
                    o[axis] += 1

                def corner(da, db):
                    p = list(o)
                    p[a] += da
                    p[b] += db
                    return vertex(tuple(p))

                # (a, b) is right-handed with +axis: counter-clockwise seen from +axis.
                if direction > 0:
                    faces.append([corner(0, 0), corner(1, 0), corner(1, 1), corner(0, 1)])
                else:
                    faces.append([corner(0, 0), corner(0, 1), corner(1, 1), corner(1, 0)])
    return vertices, faces


def cube():
    return voxel_surface([(0, 0, 0)], 20.0)


def genus1():
    cells = [(x, y, 0) for x in range(3) for y in range(3) if (x, y) != (1, 1)]
    return voxel_surface(cells, 10.0)


def genus2():
    cells = [(x, y, 0) for x in range(5) for y in range(3) if not (y == 1 and x in (1, 3))]
    return voxel_surface(cells, 10.0)


def tube(sides=6, rings=3, radius=10.0, height=30.0):
    vertices = []
    for r in range(rings):
        for i in range(sides):
            a = 2 * math.pi * i / sides
            vertices.append((radius * math.cos(a), radius * math.sin(a), height * r / (rings - 1)))
    faces = [list(range(sides - 1, -1, -1))]  # the cap at z = 0 faces -z
    for r in range(rings - 1):
        for i in range(sides):
            j = (i + 1) % sides
            faces.append([r * sides + i, r * sides + j, (r + 1) * sides + j, (r + 1) * sides + i])
    return vertices, faces


def octahedron(s=10.0):
    vertices = [(s, 0, 0), (-s, 0, 0), (0, s, 0), (0, -s, 0), (0, 0, s), (0, 0, -s)]
    faces = [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]]
    return vertices, faces


def number(x):
    x = 0.0 if abs(x) < 1e-12 else x
    text = repr(round(x, 12))
    return text[:-2] if text.endswith(".0") else text


def write_obj(path, title, vertices, faces):
    lines = [f"# carpus generator polyhedron: {title}",
             f"# {len(vertices)} vertices, {len(faces)} faces, mm, counter-clockwise seen from outside",
             "# made by scripts/make_generators.py"]
    lines += ["v " + " ".join(number(c) for c in v) for v in vertices]
    lines += ["f " + " ".join(str(i + 1) for i in f) for f in faces]
    tmp = path + ".tmp"
    with open(tmp, "w", encoding="ascii", newline="\n") as out:
        out.write("\n".join(lines) + "\n")
    os.replace(tmp, path)


def main():
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out_dir = sys.argv[1] if len(sys.argv) > 1 else os.path.join(root, "data", "generators")
    os.makedirs(out_dir, exist_ok=True)
    shapes = [
        ("cube", "cube, genus 0, 20 mm", cube()),
        ("genus1", "ring of 8 voxels around a hole, genus 1", genus1()),
        ("genus2", "5 x 3 voxel slab with two holes, genus 2", genus2()),
        ("tube", "hexagonal tube closed at z = 0, open at the top (one boundary loop)", tube()),
        ("octahedron", "octahedron, triangles, genus 0", octahedron()),
    ]
    for name, title, (vertices, faces) in shapes:
        write_obj(os.path.join(out_dir, name + ".obj"), title, vertices, faces)


if __name__ == "__main__":
    main()
