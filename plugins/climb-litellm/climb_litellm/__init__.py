"""CLIMB's litellm language-model backend; see :mod:`climb_litellm.plugin`."""
