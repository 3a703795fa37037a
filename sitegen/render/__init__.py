"""Renderers: the site (:mod:`sitegen.render.site`) and the paper (:mod:`sitegen.render.paper`).

Both read the results store only, never the analysis, and both round numbers through the one
formatter, :func:`sitegen.render.format.fmt`.
"""
