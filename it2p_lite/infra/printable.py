"""User-supplied text (paths, commands, typed answers) made safe to print: control
characters are escaped as Python writes them in a string literal (a newline as ``\\n``,
ESC as ``\\x1b``), so a file name cannot forge a second line or drive the terminal."""


def printable(text) -> str:
    """``str(text)`` with every unprintable character (newline, tab, ESC, other control
    and format characters, undecodable bytes) escaped; printable text, spaces included,
    is left as it is."""
    text = str(text)
    if text.isprintable():
        return text
    return "".join(ch if ch.isprintable() else repr(ch)[1:-1] for ch in text)
