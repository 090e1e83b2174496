"""A stand-in for ``UILayout`` that records what a panel's draw code asks for."""

import itertools

_serial = itertools.count()


class RecordingLayout:
    """Stands in for ``UILayout``: records what the draw code asks for.

    Each call is recorded as (kind, args, kwargs); ``prop`` and ``prop_search``
    also record, as kwargs["split"], whether their layout (or a parent) splits
    the label off to the left (``use_property_split``), as ``UILayout`` does;
    ``operator`` records kwargs["layout"], a number naming the layout it is in.
    """

    def __init__(self, calls, use_property_split=False, active=True):
        self.calls = calls
        self.active = active
        self.use_property_split = use_property_split
        self.use_property_decorate = True
        self.serial = next(_serial)

    def _record(self, kind, *args, **kwargs):
        self.calls.append((kind, args, kwargs))
        return RecordingLayout(self.calls, self.use_property_split, self.active)

    def row(self, **kwargs):
        return self._record("row", **kwargs)

    def column(self, **kwargs):
        return self._record("column", **kwargs)

    def box(self):
        return self._record("box")

    def prop(self, data, name, **kwargs):
        if not self.active:  # greyed out by the draw code
            self._record("inactive prop", name)
        return self._record("prop", data, name, split=self.use_property_split, **kwargs)

    def prop_search(self, data, name, search_data, search_name, **kwargs):
        return self._record(
            "prop_search",
            data,
            name,
            search_data,
            search_name,
            split=self.use_property_split,
            **kwargs,
        )

    def operator(self, identifier, **kwargs):
        return self._record("operator", identifier, layout=self.serial, **kwargs)

    def label(self, **kwargs):
        return self._record("label", **kwargs)

    def template_list(self, *args, **kwargs):
        return self._record("template_list", *args, **kwargs)
