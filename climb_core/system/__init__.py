"""A system: its spec, composing it from installed components, and the observers of its run.

- ``spec``: reading and checking YAML specs (one component per role, settings, tasks), with
  every error located by file, YAML path and line;
- ``compose``: building a ``System`` from a spec and running it on the spec's tasks;
- ``observers``: the console reporter, the JSON-lines run log and the transcript writer.
"""
