"""``jaxsim info MODEL``: DoF, bodies, total mass, contact points and terrain of a model."""

from __future__ import annotations

import json

from jaxsim.cli.options import add_model_options, load_model


def add_parser(sub) -> None:
    """Add ``jaxsim info`` and its flags to the subcommands ``sub``."""
    s = sub.add_parser("info", help="DoF, bodies, mass, contact points, terrain of a model")
    s.add_argument("model", help="MJCF .xml, URDF .urdf, or 'humanoid'")
    s.add_argument("--json", action="store_true")
    add_model_options(s, floor=True)
    s.set_defaults(func=cmd_info)


def cmd_info(args) -> int:
    """``jaxsim info``: print the model's sizes, mass, contact points and terrain (a table, or
    JSON with ``--json``); exit status 0."""
    from jaxsim.model import from_mjmodel

    loaded = load_model(args.model, args)
    model = from_mjmodel(loaded.mjmodel, loaded.source)
    topo = model.topo
    info = {
        "model": loaded.source,
        "kind": loaded.kind,
        "nq": topo.nq,
        "nv": topo.nv,
        "nu": topo.nu,
        "bodies": topo.nbody - 1,
        "joints": topo.njnt,
        "coupled_joints": topo.ncoupling,
        "loop_closures": topo.nequality,
        "tendons": topo.ntendon,
        "floating_base": topo.floating_base,
        "total_mass_kg": float(model.body_mass.sum()),
        "timestep_s": float(model.timestep),
        "tree_levels": len(topo.levels),
    }
    info.update(_scene_info(loaded, model))
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        width = max(len(k) for k in info)
        for k, v in info.items():
            print(f"{k:<{width}}  {v}")
    return 0


def _scene_info(loaded, model) -> dict:
    """Contact points (in all and per body) and terrain of the model, and the moving bodies
    without any contact point."""
    from jaxsim import contact, terrain

    points = contact.contact_points_from_mjmodel(
        loaded.mjmodel, model, mesh_points=loaded.mesh_points or contact.MESH_POINTS)
    topo = model.topo
    bodies = points.body
    per_body = {}
    for b in bodies:
        per_body[topo.body_names[b]] = per_body.get(topo.body_names[b], 0) + 1
    weld = loaded.mjmodel.body_weldid
    without = [topo.body_names[b] for b in range(1, topo.nbody)
               if weld[b] != 0 and b not in set(bodies)]
    return {"contact_points": len(bodies), "contact_points_per_body": per_body,
            "bodies_without_contact": without,
            "terrain": terrain.describe(terrain.terrain_from_mjmodel(loaded.mjmodel))}
