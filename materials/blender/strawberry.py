"""Strawberry shader node groups (bpy): skin as in the paper, achenes, and the shared leaf/stem texture.

Skin, following the paper: a Gradient Texture along the berry's axis (0 at the tip, 1 at the calyx) minus
a Perlin Noise Texture (Mix, SUBTRACT) gives a factor that is largest toward the calyx and broken up by the
noise there; that factor blends the red with a subtle yellow in a Mix node set to ADD; the result feeds a
Principled BSDF with subsurface scattering. Our extension: the red comes from a ripeness ramp (unripe
green-white, turning pink, ripe deep red) evaluated on a *local* ripeness that runs ahead at the tip, and a
per-instance hue/value jitter driven by a seed through a White Noise texture.
"""

from __future__ import annotations

from .. import palette
from .nodes import color_ramp, link, material_with_group, math, new_group, node

SKIN_GROUP = "Strawberry Skin"
ACHENE_GROUP = "Strawberry Achene"
LEAF_GROUP = "Strawberry Leaf"

SKIN_INPUTS = [
    # name, type, default, min, max
    ("Ripeness", "NodeSocketFloat", 0.95, 0.0, 1.0),
    ("Body Z Min", "NodeSocketFloat", -0.017, -1.0, 1.0),
    ("Body Z Max", "NodeSocketFloat", 0.017, -1.0, 1.0),
    ("Noise Scale", "NodeSocketFloat", 6.0, 0.0, 100.0),
    ("Noise Detail", "NodeSocketFloat", 4.0, 0.0, 15.0),
    ("Noise Strength", "NodeSocketFloat", 0.55, 0.0, 1.0),
    ("Gradient Bias", "NodeSocketFloat", -0.25, -1.0, 1.0),
    ("Yellow Tint", "NodeSocketColor", (*palette.srgb_to_linear(palette.SKIN_YELLOW_SRGB), 1.0)),
    ("Yellow Amount", "NodeSocketFloat", 0.18, 0.0, 1.0),
    ("Subsurface Weight", "NodeSocketFloat", 0.35, 0.0, 1.0),
    ("Subsurface Scale", "NodeSocketFloat", 0.004, 0.0, 0.1),
    ("Roughness", "NodeSocketFloat", 0.32, 0.0, 1.0),
    ("Coat Weight", "NodeSocketFloat", 0.25, 0.0, 1.0),
    # defaults keep every base colour inside SKIN_LAB_BOUNDS (tests/test_berry_colour.py)
    ("Hue Jitter", "NodeSocketFloat", palette.HUE_JITTER, 0.0, 0.2),
    ("Value Jitter", "NodeSocketFloat", palette.VALUE_JITTER, 0.0, 0.5),
    ("Instance Seed", "NodeSocketFloat", 0.0, -1e6, 1e6),
]


def _instance_random(t, gin, loc):
    """A value in [0, 1) from the group's Instance Seed (White Noise, 1D): stable per seed."""
    wn = node(t, "ShaderNodeTexWhiteNoise", loc, label="Seed Noise", noise_dimensions="1D")
    link(t, gin.outputs["Instance Seed"], wn.inputs["W"])
    return wn.outputs["Value"]


def _jitter(t, gin, color_socket, rnd, loc):
    """Hue/value jitter of a colour from the instance random value."""
    hsv = node(t, "ShaderNodeHueSaturation", loc, label="Instance Jitter")
    # hue = 0.5 + jitter * (2 r - 1); value = 1 + vjitter * (2 r' - 1)
    centred = math(
        t,
        "SUBTRACT",
        math(t, "MULTIPLY", rnd, 2.0, (loc[0] - 400, loc[1] - 200)),
        1.0,
        (loc[0] - 250, loc[1] - 200),
    )
    hue = math(t, "MULTIPLY_ADD", centred, gin.outputs["Hue Jitter"], (loc[0] - 100, loc[1] - 150))
    # MULTIPLY_ADD: a * b + c
    hue.node.inputs[2].default_value = 0.5
    rnd2 = math(
        t,
        "FRACT",
        math(t, "MULTIPLY", rnd, 7.31, (loc[0] - 400, loc[1] - 350)),
        None,
        (loc[0] - 250, loc[1] - 350),
    )
    c2 = math(
        t,
        "SUBTRACT",
        math(t, "MULTIPLY", rnd2, 2.0, (loc[0] - 250, loc[1] - 450)),
        1.0,
        (loc[0] - 100, loc[1] - 450),
    )
    val = math(t, "MULTIPLY_ADD", c2, gin.outputs["Value Jitter"], (loc[0] - 100, loc[1] - 300))
    val.node.inputs[2].default_value = 1.0
    link(t, hue, hsv.inputs["Hue"])
    link(t, val, hsv.inputs["Value"])
    link(t, color_socket, hsv.inputs["Color"])
    return hsv.outputs["Color"]


def _height01(t, gin, loc):
    """Object-space Z mapped to [0, 1] over the body (tip to calyx)."""
    tc = node(t, "ShaderNodeTexCoord", loc, label="Coordinates")
    sep = node(t, "ShaderNodeSeparateXYZ", (loc[0] + 180, loc[1]))
    link(t, tc.outputs["Object"], sep.inputs["Vector"])
    mr = node(t, "ShaderNodeMapRange", (loc[0] + 360, loc[1]), label="Body Height", clamp=True)
    link(t, sep.outputs["Z"], mr.inputs["Value"])
    link(t, gin.outputs["Body Z Min"], mr.inputs["From Min"])
    link(t, gin.outputs["Body Z Max"], mr.inputs["From Max"])
    return tc, mr.outputs["Result"]


def build_skin_group():
    ng, gin, gout = new_group(SKIN_GROUP, SKIN_INPUTS, [("BSDF", "NodeSocketShader")])
    t = ng
    tc, h = _height01(t, gin, (-1000, 300))

    # Gradient Texture along the axis: feed (height, 0, 0) so LINEAR gives the height itself.
    comb = node(t, "ShaderNodeCombineXYZ", (-450, 400))
    link(t, h, comb.inputs["X"])
    grad = node(t, "ShaderNodeTexGradient", (-300, 400), label="Gradient", gradient_type="LINEAR")
    link(t, comb.outputs["Vector"], grad.inputs["Vector"])

    noise = node(
        t, "ShaderNodeTexNoise", (-300, 150), label="Perlin Noise", noise_dimensions="3D", noise_type="FBM"
    )
    link(t, tc.outputs["Object"], noise.inputs["Vector"])
    # Object coordinates are metres: scale so "Noise Scale" means features per berry (~3 cm).
    sc = math(t, "MULTIPLY", gin.outputs["Noise Scale"], 33.0, (-500, 100))
    link(t, sc, noise.inputs["Scale"])
    link(t, gin.outputs["Noise Detail"], noise.inputs["Detail"])

    # gradient (shifted by the bias) minus noise: SUBTRACT blend; noise matters most near the calyx
    bias = node(
        t,
        "ShaderNodeMix",
        (-100, 450),
        label="Gradient Bias",
        data_type="RGBA",
        blend_type="ADD",
        clamp_result=True,
    )
    bias.inputs["Factor"].default_value = 1.0
    link(t, grad.outputs["Color"], bias.inputs["A"])
    bias_rgb = node(t, "ShaderNodeCombineColor", (-300, 550))
    for ch in ("Red", "Green", "Blue"):
        link(t, gin.outputs["Gradient Bias"], bias_rgb.inputs[ch])
    link(t, bias_rgb.outputs["Color"], bias.inputs["B"])

    sub = node(
        t,
        "ShaderNodeMix",
        (100, 350),
        label="Gradient minus Noise",
        data_type="RGBA",
        blend_type="SUBTRACT",
        clamp_result=True,
    )
    link(t, gin.outputs["Noise Strength"], sub.inputs["Factor"])
    link(t, bias.outputs["Result"], sub.inputs["A"])
    link(t, noise.outputs["Color"], sub.inputs["B"])
    fac = math(t, "MULTIPLY", sub.outputs["Result"], gin.outputs["Yellow Amount"], (300, 350), clamp=True)

    # ripeness colour: local ripeness = clamp(R (1 + lead) - lead * height)
    lr = math(t, "MULTIPLY", gin.outputs["Ripeness"], 1.0 + palette.TIP_LEAD, (-450, -50))
    lr = math(
        t,
        "SUBTRACT",
        lr,
        math(t, "MULTIPLY", h, palette.TIP_LEAD, (-450, -150)),
        (-300, -50),
        clamp=True,
        label="Local Ripeness",
    )
    ramp = color_ramp(t, palette.linear_stops(palette.SKIN_STOPS_SRGB), (-150, -50), label="Ripeness Ramp")
    link(t, lr, ramp.inputs["Fac"])
    rnd = _instance_random(t, gin, (-700, -400))
    red = _jitter(t, gin, ramp.outputs["Color"], rnd, (150, -150))

    add = node(
        t,
        "ShaderNodeMix",
        (400, 100),
        label="Yellow Add",
        data_type="RGBA",
        blend_type="ADD",
        clamp_result=True,
    )
    link(t, fac, add.inputs["Factor"])
    link(t, red, add.inputs["A"])
    link(t, gin.outputs["Yellow Tint"], add.inputs["B"])

    bsdf = node(t, "ShaderNodeBsdfPrincipled", (650, 0), label="Skin BSDF", subsurface_method="BURLEY")
    link(t, add.outputs["Result"], bsdf.inputs["Base Color"])
    link(t, gin.outputs["Subsurface Weight"], bsdf.inputs["Subsurface Weight"])
    link(t, gin.outputs["Subsurface Scale"], bsdf.inputs["Subsurface Scale"])
    bsdf.inputs["Subsurface Radius"].default_value = (1.0, 0.25, 0.12)  # red scatters deepest
    link(t, gin.outputs["Roughness"], bsdf.inputs["Roughness"])
    link(t, gin.outputs["Coat Weight"], bsdf.inputs["Coat Weight"])
    bsdf.inputs["Coat Roughness"].default_value = 0.15
    gout.location = (900, 0)
    link(t, bsdf.outputs["BSDF"], gout.inputs["BSDF"])
    return ng


def build_achene_group():
    """Achene colour from the ripeness ramp, varied per achene: a Voronoi cell (about one achene spacing, in
    object space) gives each achene its own random value, which darkens ripe achenes towards red-brown and
    jitters their lightness, so they read as seeds of a real fruit, not a lattice of identical dots."""
    ng, gin, gout = new_group(
        ACHENE_GROUP,
        [("Ripeness", "NodeSocketFloat", 0.95, 0.0, 1.0), ("Roughness", "NodeSocketFloat", 0.45, 0.0, 1.0)],
        [("BSDF", "NodeSocketShader")],
    )
    t = ng
    ramp = color_ramp(t, palette.linear_stops(palette.ACHENE_STOPS_SRGB), (-300, 0), label="Achene Ramp")
    link(t, gin.outputs["Ripeness"], ramp.inputs["Fac"])
    tc = node(t, "ShaderNodeTexCoord", (-900, -300))
    vor = node(t, "ShaderNodeTexVoronoi", (-700, -300), label="Per Achene", voronoi_dimensions="3D")
    link(t, tc.outputs["Object"], vor.inputs["Vector"])
    vor.inputs["Scale"].default_value = 330.0  # cells ~3 mm across (object space is metres): one per achene
    sep = node(t, "ShaderNodeSeparateColor", (-500, -300))
    link(t, vor.outputs["Color"], sep.inputs["Color"])
    # red-brown share: none on unripe fruit, up to 0.9 of the achenes' colour on fully ripe fruit
    ripe = node(t, "ShaderNodeMapRange", (-500, -500), label="Ripe Only", clamp=True)
    link(t, gin.outputs["Ripeness"], ripe.inputs["Value"])
    ripe.inputs["From Min"].default_value = 0.6
    ripe.inputs["From Max"].default_value = 1.0
    fac = math(
        t,
        "MULTIPLY",
        math(t, "MULTIPLY", sep.outputs["Red"], ripe.outputs["Result"], (-300, -400)),
        0.9,
        (-150, -400),
    )
    dark = node(t, "ShaderNodeMix", (0, 0), label="Red-brown", data_type="RGBA", blend_type="MIX")
    link(t, fac, dark.inputs["Factor"])
    link(t, ramp.outputs["Color"], dark.inputs["A"])
    dark.inputs["B"].default_value = (*palette.srgb_to_linear(palette.ACHENE_RIPE_DARK_SRGB), 1.0)
    hsv = node(t, "ShaderNodeHueSaturation", (200, 0), label="Achene Value")
    val = math(t, "MULTIPLY_ADD", sep.outputs["Green"], 0.5, (0, -250))  # value x 0.75 - 1.25
    val.node.inputs[2].default_value = 0.75
    link(t, val, hsv.inputs["Value"])
    link(t, dark.outputs["Result"], hsv.inputs["Color"])
    bsdf = node(t, "ShaderNodeBsdfPrincipled", (400, 0), label="Achene BSDF")
    link(t, hsv.outputs["Color"], bsdf.inputs["Base Color"])
    link(t, gin.outputs["Roughness"], bsdf.inputs["Roughness"])
    gout.location = (650, 0)
    link(t, bsdf.outputs["BSDF"], gout.inputs["BSDF"])
    return ng


def build_leaf_group():
    """One texture for sepals and stem: UV-driven noise between two greens, a little subsurface."""
    ng, gin, gout = new_group(
        LEAF_GROUP,
        [
            ("Dark", "NodeSocketColor", (*palette.srgb_to_linear(palette.LEAF_DARK_SRGB), 1.0)),
            ("Light", "NodeSocketColor", (*palette.srgb_to_linear(palette.LEAF_LIGHT_SRGB), 1.0)),
            ("Noise Scale", "NodeSocketFloat", 12.0, 0.0, 200.0),
            ("Dryness", "NodeSocketFloat", 0.0, 0.0, 1.0),
            ("Subsurface Weight", "NodeSocketFloat", 0.15, 0.0, 1.0),
            ("Hue Jitter", "NodeSocketFloat", 0.03, 0.0, 0.2),
            ("Value Jitter", "NodeSocketFloat", 0.15, 0.0, 0.5),
            ("Instance Seed", "NodeSocketFloat", 0.0, -1e6, 1e6),
        ],
        [("BSDF", "NodeSocketShader")],
    )
    t = ng
    tc = node(t, "ShaderNodeTexCoord", (-1000, 0))
    noise = node(t, "ShaderNodeTexNoise", (-750, 0), label="Leaf Noise", noise_dimensions="3D")
    link(t, tc.outputs["UV"], noise.inputs["Vector"])
    link(t, gin.outputs["Noise Scale"], noise.inputs["Scale"])
    mix = node(t, "ShaderNodeMix", (-500, 0), label="Leaf Greens", data_type="RGBA", blend_type="MIX")
    link(t, noise.outputs["Fac"], mix.inputs["Factor"])
    link(t, gin.outputs["Dark"], mix.inputs["A"])
    link(t, gin.outputs["Light"], mix.inputs["B"])
    dry = node(t, "ShaderNodeMix", (-300, 0), label="Dryness", data_type="RGBA", blend_type="MIX")
    link(t, gin.outputs["Dryness"], dry.inputs["Factor"])
    link(t, mix.outputs["Result"], dry.inputs["A"])
    dry.inputs["B"].default_value = (0.25, 0.18, 0.06, 1.0)
    rnd = _instance_random(t, gin, (-700, -400))
    col = _jitter(t, gin, dry.outputs["Result"], rnd, (0, -100))
    bsdf = node(t, "ShaderNodeBsdfPrincipled", (250, 0), label="Leaf BSDF", subsurface_method="BURLEY")
    link(t, col, bsdf.inputs["Base Color"])
    link(t, gin.outputs["Subsurface Weight"], bsdf.inputs["Subsurface Weight"])
    bsdf.inputs["Subsurface Scale"].default_value = 0.002
    bsdf.inputs["Roughness"].default_value = 0.55
    link(t, bsdf.outputs["BSDF"], gout.inputs["BSDF"])
    return ng


def ensure_groups():
    """Build the three groups once per .blend; return them."""
    import bpy

    out = []
    for name, builder in (
        (SKIN_GROUP, build_skin_group),
        (ACHENE_GROUP, build_achene_group),
        (LEAF_GROUP, build_leaf_group),
    ):
        g = bpy.data.node_groups.get(name)
        out.append(g if g is not None else builder())
    return tuple(out)


def strawberry_materials(
    name: str,
    ripeness: float,
    body_z_range_m: tuple[float, float],
    seed: int = 0,
    subsurface_method: str = "BURLEY",
    skin_overrides: dict | None = None,
):
    """The three materials (skin, achene, leaf) for one strawberry instance, in part-id order."""
    skin_g, ach_g, leaf_g = ensure_groups()
    set_subsurface_method(skin_g, subsurface_method)
    vals = {
        "Ripeness": float(ripeness),
        "Body Z Min": float(body_z_range_m[0]),
        "Body Z Max": float(body_z_range_m[1]),
        "Instance Seed": float(seed % 100003),
    }
    vals.update(skin_overrides or {})
    skin = material_with_group(f"{name}_skin", skin_g, vals)
    ach = material_with_group(f"{name}_achene", ach_g, {"Ripeness": float(ripeness)})
    leaf = material_with_group(
        f"{name}_leaf", leaf_g, {"Instance Seed": float(seed % 100003), "Dryness": 0.0}
    )
    return skin, ach, leaf


def set_subsurface_method(group, method: str):
    allowed = ("BURLEY", "RANDOM_WALK", "RANDOM_WALK_SKIN")
    if method not in allowed:
        raise ValueError(f"subsurface method must be one of {allowed}, got {method!r}")
    for n in group.nodes:
        if n.bl_idname == "ShaderNodeBsdfPrincipled":
            n.subsurface_method = method
