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
  capsule.obj     the generic genus-0 generator for any carpal bone: an ellipsoid-like capsule
                  (24 x 16 x 12 mm) of 5 rings of 8 vertices along x and a tip vertex at each end,
                  all quads (42 vertices, 40 faces); the fit's alignment scales and turns it onto
                  the data's principal axes
With --carpus PATH_TO_CARPUS_BINARY, also the bone-type generators, written by `carpus phantom`
from the nominal phantom shapes (docs/phantom.md):
  scaphoid.obj, lunate.obj, capitate.obj   genus 0, rings of 8 vertices swept along the bone
  radius.obj      a truncated long bone: rings swept up the shaft, open at the cut (one boundary
                  loop), closed by a cap over the distal end
Run from anywhere: /usr/bin/python3 scripts/make_generators.py [--carpus BIN] [OUTPUT_DIR]
"""
import math
import os
import shutil
import subprocess
import sys
import tempfile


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


def capsule(rings=5, ring_size=8, a=12.0, b=8.0, c=6.0):
    """Rings at polar angles pi*(i+1)/(rings+1) of an ellipsoid with half-axes a, b, c; 4 quads per cap."""
    vertices = []
    for i in range(rings):
        theta = math.pi * (i + 1) / (rings + 1)
        x, r = -a * math.cos(theta), math.sin(theta)
        for k in range(ring_size):
            phi = 2 * math.pi * (k + 0.5) / ring_size
            vertices.append((x, b * r * math.cos(phi), c * r * math.sin(phi)))

    def vid(i, k):
        return i * ring_size + k % ring_size

    faces = []
    for i in range(rings - 1):
        for k in range(ring_size):
            faces.append([vid(i, k), vid(i, k + 1), vid(i + 1, k + 1), vid(i + 1, k)])
    low, high = len(vertices), len(vertices) + 1
    vertices += [(-a, 0.0, 0.0), (a, 0.0, 0.0)]
    for k in range(0, ring_size, 2):
        faces.append([vid(0, k + 2), vid(0, k + 1), vid(0, k), low])
        faces.append([vid(rings - 1, k), vid(rings - 1, k + 1), vid(rings - 1, k + 2), high])
    return vertices, faces


def bone_type_generators(carpus, out_dir):
    """The phantom generator of each nominal bone-type shape, via `carpus phantom` (full precision)."""
    for shape in ("scaphoid", "lunate", "capitate", "radius"):
        with tempfile.TemporaryDirectory() as tmp:
            subprocess.run([carpus, "phantom", "--shape", shape, "-o", tmp], check=True, stdout=subprocess.DEVNULL)
            with open(os.path.join(tmp, "generator.obj"), encoding="ascii") as f:
                body = [line for line in f if not line.startswith("#")]
        head = [f"# carpus generator polyhedron: {shape}, the phantom generator of the nominal {shape} shape\n",
                "# mm, counter-clockwise seen from outside\n",
                f"# made by scripts/make_generators.py --carpus (carpus phantom --shape {shape})\n"]
        path = os.path.join(out_dir, shape + ".obj")
        with open(path + ".tmp", "w", encoding="ascii", newline="\n") as out:
            out.writelines(head + body)
        os.replace(path + ".tmp", path)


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
    args = sys.argv[1:]
    carpus = None
    if args[:1] == ["--carpus"]:
        if len(args) < 2:
            sys.exit("make_generators.py: --carpus needs the path of the carpus binary")
        carpus = shutil.which(args[1]) or args[1]
        args = args[2:]
    out_dir = args[0] if args else os.path.join(root, "data", "generators")
    os.makedirs(out_dir, exist_ok=True)
    shapes = [
        ("cube", "cube, genus 0, 20 mm", cube()),
        ("genus1", "ring of 8 voxels around a hole, genus 1", genus1()),
        ("genus2", "5 x 3 voxel slab with two holes, genus 2", genus2()),
        ("tube", "hexagonal tube closed at z = 0, open at the top (one boundary loop)", tube()),
        ("octahedron", "octahedron, triangles, genus 0", octahedron()),
        ("capsule", "generic genus-0 capsule for any carpal bone, 5 rings of 8 and two tips", capsule()),
    ]
    for name, title, (vertices, faces) in shapes:
        write_obj(os.path.join(out_dir, name + ".obj"), title, vertices, faces)
    if carpus:
        bone_type_generators(carpus, out_dir)


if __name__ == "__main__":
    main()
