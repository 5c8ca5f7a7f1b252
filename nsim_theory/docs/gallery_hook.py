"""MkDocs hook: mkdocs-gallery writes its links for directory URLs, and this site uses file URLs.

On the tutorials' pages a link to a tutorial by its bare page name (``href="t1_own_law"``) is
completed to that page (``t1_own_law.html``) when the page exists, and an image whose ``srcset``
is its ``src`` one folder up (``src="images/x.png" srcset="../images/x.png"``) gets its ``src``
as ``srcset``, so the browser loads the file that is there.
"""

from __future__ import annotations

import posixpath
import re

_HREF = re.compile(r'href="([\w.-]+)"')
_IMG = re.compile(r'(<img\b[^>]*\bsrc="([^"]+)"[^>]*\bsrcset=")\.\./\2(")')


def on_page_content(html: str, page, config, files):
    if "mkd-glr" not in html and "mkd_glr" not in html:
        return html
    folder = posixpath.dirname(page.file.src_uri)

    def link(m):
        name = m.group(1)
        if "." not in name and files.get_file_from_path(posixpath.join(folder, name + ".md")) is not None:
            return f'href="{name}.html"'
        return m.group(0)
    html = _HREF.sub(link, html)
    return _IMG.sub(lambda m: m.group(1) + m.group(2) + m.group(3), html)
