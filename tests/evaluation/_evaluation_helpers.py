"""Helpers shared by the evaluation tests."""

from html.parser import HTMLParser


class _Imgs(HTMLParser):
    def __init__(self):
        super().__init__()
        self.srcs = []

    def handle_starttag(self, tag, attrs):
        if tag == "img":
            self.srcs.append(dict(attrs)["src"])


def embedded_images(html: str) -> list[str]:
    """The ``src`` of every ``<img>`` in ``html``, in document order."""
    parser = _Imgs()
    parser.feed(html)
    return parser.srcs
