"""Scenes of the scenario library for tests (built once per process)."""

from functools import lru_cache

from scenarios.build import build
from scenarios.spec import load_scenario
from sim.scene import Scene


@lru_cache(maxsize=8)
def library_scene(name: str, with_actors: bool = True) -> Scene:
    """The scene of library scenario `name`; without actors, only its static world and ego motion."""
    scene = build(load_scenario(name)).scene
    if with_actors:
        return scene
    return Scene(tuple(o for o in scene.objects if o.is_static), scene.ego, scene.reflectors)
