"""A stand-in for ``UILayout`` that records what a panel's draw code asks for."""


class RecordingLayout:
    """Stands in for ``UILayout``: records what the draw code asks for."""

    def __init__(self, calls):
        self.calls = calls
        self.active = True

    def _record(self, kind, *args, **kwargs):
        self.calls.append((kind, args, kwargs))
        return RecordingLayout(self.calls)

    def row(self, **kwargs):
        return self._record("row", **kwargs)

    def column(self, **kwargs):
        return self._record("column", **kwargs)

    def box(self):
        return self._record("box")

    def prop(self, data, name, **kwargs):
        if not self.active:  # greyed out by the draw code
            self._record("inactive prop", name)
        return self._record("prop", data, name, **kwargs)

    def prop_search(self, data, name, search_data, search_name, **kwargs):
        return self._record("prop_search", data, name, search_data, search_name, **kwargs)

    def operator(self, identifier, **kwargs):
        return self._record("operator", identifier, **kwargs)

    def label(self, **kwargs):
        return self._record("label", **kwargs)

    def template_list(self, *args, **kwargs):
        return self._record("template_list", *args, **kwargs)
