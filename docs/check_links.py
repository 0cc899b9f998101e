#!/usr/bin/env python3
"""Checks the links of the built user guide (mdbook does not).

Usage: check_links.py BOOK_DIR

Every relative link and image of the book's own pages (not of the API
docs under BOOK_DIR/api, which rustdoc checks itself with -D warnings)
must name a file that exists, and a `#fragment` an id or anchor in it.
Links to other sites are not followed (the build is offline). Prints one
line per broken link and exits 1 if there is any.
"""

import html.parser
import pathlib
import sys
import urllib.parse


class Page(html.parser.HTMLParser):
    """The links and the ids of one HTML file."""

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.links = []
        self.ids = set()

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        for key in ("id", "name"):
            if attrs.get(key):
                self.ids.add(attrs[key])
        target = attrs.get("href") if tag in ("a", "link") else attrs.get("src") if tag == "img" else None
        if target:
            self.links.append(target)


_parsed = {}


def parse(path):
    if path not in _parsed:
        page = Page()
        page.feed(path.read_text(encoding="utf-8", errors="replace"))
        _parsed[path] = page
    return _parsed[path]


def broken_links(book):
    api = book / "api"
    for source in sorted(book.rglob("*.html")):
        # The API docs are rustdoc's; 404.html is served from the site root.
        if api in source.parents or source.name == "404.html":
            continue
        for link in parse(source).links:
            url = urllib.parse.urlsplit(link)
            if url.scheme or url.netloc or link.startswith("/"):
                continue
            target = source if not url.path else (source.parent / urllib.parse.unquote(url.path)).resolve()
            if target.is_dir():
                target = target / "index.html"
            if not target.is_file():
                yield source, link, "no such file"
                continue
            fragment = urllib.parse.unquote(url.fragment)
            if fragment and target.suffix == ".html" and fragment not in parse(target).ids:
                yield source, link, f"no id {fragment!r} in {target.relative_to(book.resolve()) if book.resolve() in target.parents else target}"


def main():
    if len(sys.argv) != 2:
        sys.exit(__doc__.strip().splitlines()[2])
    book = pathlib.Path(sys.argv[1])
    if not (book / "index.html").is_file():
        sys.exit(f"check_links: {book} holds no built book (index.html)")
    broken = list(broken_links(book))
    for source, link, why in broken:
        print(f"{source.relative_to(book)}: broken link {link}: {why}", file=sys.stderr)
    if broken:
        print(f"check_links: {len(broken)} broken links", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
