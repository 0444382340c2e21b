"""The exercise generator: candidates drafted from the reference and proven by measurement.

`bughunt` mutates the functions of a reference region and keeps the mutants that are silent,
consequential and gradable; `sweep` (`draft predict`) varies one knob of the reference in toy
runs at seeds 0-4 and keeps the knobs whose effect is the same at every seed. Both write
candidates into exercises/suggested/, each with a `DRAFT` literal (generator version, the
mutation or knob, the measurements that qualified it); promotion stays a person's decision.
"""
