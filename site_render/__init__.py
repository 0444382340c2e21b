"""The chapter page: renders chapter/ + reference regions + figure data; checks them for drift.

`python -m site_render build|check|bless|measure` (see __main__.py). This package reads files
only: it never imports torch or `reference`, so a build or a check stays fast.
"""
