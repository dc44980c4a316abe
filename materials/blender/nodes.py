"""Small helpers for building shader node graphs with bpy (5.0 names)."""

from __future__ import annotations


def new_group(name: str, inputs: list[tuple], outputs: list[tuple]):
    """Create a fresh shader node group with the given interface.

    ``inputs``: (name, socket_type, default, min, max) tuples; ``outputs``: (name, socket_type).
    An existing group of the same name is replaced so rebuilding is idempotent.
    """
    import bpy

    old = bpy.data.node_groups.get(name)
    if old is not None:
        bpy.data.node_groups.remove(old)
    ng = bpy.data.node_groups.new(name, "ShaderNodeTree")
    for spec in inputs:
        sname, stype, default = spec[:3]
        item = ng.interface.new_socket(name=sname, in_out="INPUT", socket_type=stype)
        if default is not None:
            item.default_value = default
        if len(spec) >= 5 and stype == "NodeSocketFloat":
            item.min_value, item.max_value = spec[3], spec[4]
    for sname, stype in outputs:
        ng.interface.new_socket(name=sname, in_out="OUTPUT", socket_type=stype)
    gin = ng.nodes.new("NodeGroupInput")
    gin.location = (-1200, 0)
    gout = ng.nodes.new("NodeGroupOutput")
    gout.location = (600, 0)
    return ng, gin, gout


def node(tree, kind: str, loc=(0, 0), label: str | None = None, **props):
    """Add a node, set its mode properties first (sockets depend on them), then return it."""
    n = tree.nodes.new(kind)
    n.location = loc
    if label:
        n.label = label
        n.name = label
    for k, v in props.items():
        setattr(n, k, v)
    return n


def link(tree, out_socket, in_socket):
    return tree.links.new(out_socket, in_socket)


def math(tree, op: str, a, b=None, loc=(0, 0), clamp=False, label=None):
    """A Math node; ``a``/``b`` are sockets or numbers."""
    n = node(tree, "ShaderNodeMath", loc, label=label, operation=op, use_clamp=clamp)
    for i, v in enumerate((a, b)):
        if v is None:
            continue
        if isinstance(v, (int, float)):
            n.inputs[i].default_value = float(v)
        else:
            link(tree, v, n.inputs[i])
    return n.outputs[0]


def color_ramp(tree, stops: list[tuple[float, tuple]], loc=(0, 0), label=None):
    n = node(tree, "ShaderNodeValToRGB", loc, label=label)
    els = n.color_ramp.elements
    while len(els) < len(stops):
        els.new(0.5)
    for el, (pos, col) in zip(els, stops, strict=True):
        el.position = pos
        el.color = (*col, 1.0) if len(col) == 3 else col
    return n


def use_node_tree(idblock):
    """The node tree of a material or world, made to drive shading on every supported Blender.

    Blender 5.0 gives every new material and world a node tree and deprecates ``use_nodes`` (removed in 6.0);
    4.2-4.5, which the add-on still supports, need ``use_nodes = True`` first.
    """
    import bpy

    if bpy.app.version < (5, 0, 0):
        idblock.use_nodes = True
    return idblock.node_tree


def uses_node_tree(idblock) -> bool:
    """Whether a material or world shades through its node tree (``use_nodes`` before Blender 5.0)."""
    import bpy

    if idblock.node_tree is None:
        return False
    return bpy.app.version >= (5, 0, 0) or bool(idblock.use_nodes)


def material_with_group(name: str, group, values: dict | None = None):
    """A material whose surface is one instance of ``group``; ``values`` set the group's inputs."""
    import bpy

    mat = bpy.data.materials.new(name)
    use_node_tree(mat)
    nt = mat.node_tree
    for n in list(nt.nodes):
        nt.nodes.remove(n)
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    out.location = (300, 0)
    g = nt.nodes.new("ShaderNodeGroup")
    g.node_tree = group
    g.name = g.label = group.name
    nt.links.new(g.outputs[0], out.inputs["Surface"])
    for k, v in (values or {}).items():
        if k not in g.inputs:
            raise KeyError(
                f"node group {group.name!r} has no input {k!r}; inputs: {[i.name for i in g.inputs]}"
            )
        g.inputs[k].default_value = v
    return mat
