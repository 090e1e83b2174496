"""Work split into pieces: generators that yield a name after each bounded part of it.

A solve that a caller may have to spread over time (a refinement run from a
timer, core/refinement.py) is written as a generator: it yields the name of
the piece it has just done (a str) and returns its result
(``StopIteration.value``). Nested work runs by ``yield from``; ``named``
prefixes the inner names with the outer piece's, and ``finished`` runs a
generator at once, for a caller with no reason to stop (a converged
``deform``). A yield costs well under a microsecond, so the pieces cost
nothing next to the numpy work in each.
"""


def finished(pieces):
    """Run the generator `pieces` to its end: its return value."""
    while True:
        try:
            next(pieces)
        except StopIteration as stop:
            return stop.value


def named(prefix, pieces):
    """`pieces` with each name yielded as "prefix: name"; returns what `pieces` returns."""
    while True:
        try:
            name = next(pieces)
        except StopIteration as stop:
            return stop.value
        yield f"{prefix}: {name}"
