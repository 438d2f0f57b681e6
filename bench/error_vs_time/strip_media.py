#!/usr/bin/env python3
"""Writes a copy of a pbrt-v4 scene with its participating media switched
off, for renderers (metrofarm today) that do not support media.

  bench/error_vs_time/strip_media.py IN.pbrt OUT.pbrt

Removed: every MakeNamedMedium and MediumInterface directive, every
material of type "interface" (a medium boundary with no surface of its
own: without the medium there is nothing there), the NamedMaterial
directives that select one, and the shapes drawn with it. Everything else
is copied unchanged, line for line. Relative paths in the scene (meshes,
textures) are not rewritten: write OUT next to IN, or give the renderer
the scene's folder. Prints what it removed."""
import re
import sys

DIRECTIVE = re.compile(r"^\s*([A-Z][A-Za-z]*)\b")


def statements(lines):
    """Groups lines into statements: a directive line and the parameter
    lines after it (comments and blank lines go with the one before)."""
    out = []
    for line in lines:
        m = DIRECTIVE.match(line)
        if m or not out:
            out.append([m.group(1) if m else None, [line]])
        else:
            out[-1][1].append(line)
    return out


def first_string(text):
    m = re.search(r'"([^"]*)"', text)
    return m.group(1) if m else None


def strip(lines):
    stmts = statements(lines)
    interface = set()
    for name, body in stmts:
        text = "".join(body)
        if name == "MakeNamedMaterial" and re.search(
                r'"string\s+type"\s*\[?\s*"interface"', text):
            interface.add(first_string(text[len("MakeNamedMaterial"):]))
    kept, removed = [], {}
    invisible = [False]  # per attribute scope: the current material is an interface
    for name, body in stmts:
        text = "".join(body)
        drop = False
        if name in ("AttributeBegin",):
            invisible.append(invisible[-1])
        elif name in ("AttributeEnd",):
            if len(invisible) > 1:
                invisible.pop()
        elif name in ("MakeNamedMedium", "MediumInterface"):
            drop = True
        elif name == "MakeNamedMaterial" and first_string(text[len(name):]) in interface:
            drop = True
        elif name == "NamedMaterial":
            invisible[-1] = first_string(text[len(name):]) in interface
            drop = invisible[-1]
        elif name == "Material":
            invisible[-1] = first_string(text[len(name):]) == "interface"
            drop = invisible[-1]
        elif name == "Shape" and invisible[-1]:
            drop = True
        if drop:
            removed[name] = removed.get(name, 0) + 1
        else:
            kept.extend(body)
    return kept, removed


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    with open(sys.argv[1]) as f:
        kept, removed = strip(f.readlines())
    with open(sys.argv[2], "w") as f:
        f.writelines(kept)
    print("%s: removed %s" % (sys.argv[2], ", ".join(
        "%d %s" % (n, k) for k, n in sorted(removed.items())) or "nothing"))


if __name__ == "__main__":
    main()
