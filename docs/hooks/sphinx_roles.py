"""MkDocs hook: show the Sphinx roles of hiform's docstrings as plain code.

hiform's numpydoc docstrings cross-reference with Sphinx roles (``:func:`simulate```,
``:mod:`hiform.engine```, ``:math:`t_{PE}```), which Markdown renders as the role's name followed
by inline code. This hook drops the role's name from the built page, leaving the code; it fetches
nothing and changes no text otherwise.
"""

from __future__ import annotations

import re

_ROLE = re.compile(r":(?:py:)?(?:func|meth|class|mod|data|attr|obj|exc|const|math|ref|term|doc)"
                   r":(?=<code>)")


def on_page_content(html: str, **kwargs) -> str:
    return _ROLE.sub("", html)
