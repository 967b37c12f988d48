"""climb-lights: a toy CLIMB world of ceiling lights to switch on and off.

The entry point loads :mod:`climb_lights.plugin`; the components are in
:mod:`climb_lights.world`. docs/writing-a-plugin.md walks through every file.
"""
