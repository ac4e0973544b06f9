"""MkDocs hook: render the docstrings' Sphinx roles, which mkdocstrings leaves as text.

The docstrings cite code with ``:func:`name```, ``:class:``, ``:mod:``, ``:data:``, ``:attr:``,
``:meth:`` and write the paper's symbols with ``:math:`...```. In the rendered page these become
inline code and inline maths (MathJax through ``pymdownx.arithmatex``).
"""

from __future__ import annotations

import re
from typing import Any

_ROLE = re.compile(r":(?:func|class|mod|data|attr|meth|exc|obj):(<code>[^<]*</code>)")
_MATH = re.compile(r":math:<code>([^<]*)</code>")


def on_page_content(html: str, **kwargs: Any) -> str:
    """Replace the roles left in the page's HTML."""
    html = _ROLE.sub(r"\1", html)
    return _MATH.sub(r'<span class="arithmatex">\\(\1\\)</span>', html)
