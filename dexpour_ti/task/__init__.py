"""The DexPour task: scene, observations, hierarchical reward, curriculum, metrics, scripted expert."""

from dexpour_ti.task.single import register

register()
