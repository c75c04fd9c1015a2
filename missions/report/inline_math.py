r"""Inline math in report text: a small TeX subset rendered as Unicode with ``<sub>``/``<sup>``.

Greek letters, ``\bar``, ``\dot``, ``\ddot``, ``_`` subscripts, ``^``
superscripts and a few relations, written as the paper writes them.  Both
renderings (:mod:`missions.report.render`) show the same: no MathJax, nothing
to fetch, and a Markdown viewer renders the ``<sub>`` tags.

>>> math_html(r"\bar\theta, \phi_d, \eta_1, |e_X|")
'θ̄, φ<sub>d</sub>, η<sub>1</sub>, |e<sub>X</sub>|'
>>> with_math(r"the lag of $\theta_d$", plain=True)
'the lag of θd'
"""

from __future__ import annotations

import html
import re

GREEK = {
    "alpha": "α", "beta": "β", "gamma": "γ", "delta": "δ", "epsilon": "ε", "eta": "η", "theta": "θ",
    "lambda": "λ", "mu": "μ", "sigma": "σ", "tau": "τ", "phi": "φ", "psi": "ψ", "omega": "ω",
    "Theta": "Θ", "Phi": "Φ", "Psi": "Ψ", "Omega": "Ω", "Delta": "Δ",
    "le": "≤", "ge": "≥", "approx": "≈", "times": "×", "cdot": "·", "pm": "±", "infty": "∞", "to": "→",
}  # fmt: skip
#: Accents as combining characters, put after the letter they mark.
ACCENTS = {"bar": "\u0304", "overline": "\u0304", "dot": "\u0307", "ddot": "\u0308", "hat": "\u0302"}
#: One inline-math span, ``$...$`` (no ``$`` or backquote inside).
MATH = re.compile(r"\$([^$`]+)\$")


def _math_arg(tex: str, i: int) -> tuple[str, int]:
    """The next argument at ``tex[i:]`` (a {group}, a \\command or one character), rendered, and where it ends."""
    while i < len(tex) and tex[i] == " ":
        i += 1
    if i >= len(tex):
        return "", i
    if tex[i] == "{":
        depth, j = 1, i + 1
        while j < len(tex) and depth:
            depth += {"{": 1, "}": -1}.get(tex[j], 0)
            j += 1
        return math_html(tex[i + 1 : j - 1]), j
    if tex[i] == "\\":
        m = re.match(r"\\([A-Za-z]+)", tex[i:])
        if m:
            name = m.group(1)
            if name in ACCENTS:
                inner, j = _math_arg(tex, i + m.end())
                return inner + ACCENTS[name], j
            return GREEK.get(name, name), i + m.end()
    return html.escape(tex[i]), i + 1


def math_html(tex: str) -> str:
    """A TeX subset as Unicode with ``<sub>``/``<sup>`` (HTML-safe)."""
    out, i = [], 0
    while i < len(tex):
        c = tex[i]
        if c in "_^":
            arg, i = _math_arg(tex, i + 1)
            out.append(f"<sub>{arg}</sub>" if c == "_" else f"<sup>{arg}</sup>")
        elif c in "\\{":
            arg, i = _math_arg(tex, i)
            out.append(arg)
        else:
            out.append(html.escape(c))
            i += 1
    return "".join(out)


def math_text(tex: str) -> str:
    """The same without markup (for alt texts): subscripts run on."""
    return re.sub(r"</?su[bp]>", "", html.unescape(math_html(tex)))


def with_math(text: str, plain: bool = False) -> str:
    """``text`` with each ``$...$`` rendered (text outside is left as it is)."""
    return MATH.sub(lambda m: (math_text if plain else math_html)(m.group(1)), text)
