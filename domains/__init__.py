"""STAMP domains: abstract PPDDL models, problem generators, scenes and refiners."""
