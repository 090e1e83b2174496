"""The bound mesh objects of the file, so that each update visits them and no other object.

A scene of 20,000 objects with nothing bound would otherwise cost a Python loop
over all of them on every depsgraph update. The set is kept by name and
``session_uid`` (Python references die on undo and file load, and a deleted
object's would dangle); it is rebuilt from ``bpy.data`` in one loop when the
number of objects changed (an object added, duplicated, appended or deleted),
when a name no longer finds its object (a rename), and after load, undo and
redo (``clear``). A rebuild also drops the factorizations of objects that no
longer exist (``session.keep_only``), which would otherwise hold their memory
until the next load.
"""

import bpy

from . import session

_names = {}  # object name → session_uid, of the objects whose settings say bound
_object_count = None  # len(bpy.data.objects) when the set was last rebuilt


def add(obj):
    """Count `obj` as bound from now on (Bind, and a rebuild from the file)."""
    _names[obj.name] = obj.session_uid


def clear():
    """Forget the set: the next ``objects`` rebuilds it (file load, undo, redo, unregister)."""
    global _object_count
    _names.clear()
    _object_count = None


def objects():
    """The mesh objects whose settings say bound, without visiting the others."""
    if len(bpy.data.objects) != _object_count:
        _rebuild()
    found = _lookup()
    if found is None:  # renamed or replaced since the set was built
        _rebuild()
        found = _lookup()
    return found


def find(uid, name):
    """The object whose ``session_uid`` is `uid`, or None once deleted.

    `name` is where it was last seen: one lookup while it keeps that name, a
    loop over the file's objects once renamed.
    """
    obj = bpy.data.objects.get(name)
    if obj is not None and obj.session_uid == uid:
        return obj
    return next((each for each in bpy.data.objects if each.session_uid == uid), None)


def _lookup():
    found = []
    for name, uid in _names.items():
        obj = bpy.data.objects.get(name)
        if obj is None or obj.session_uid != uid:
            return None
        if obj.laplace_deform.is_bound:
            found.append(obj)
    return found


def _rebuild():
    global _object_count
    _names.clear()
    for obj in bpy.data.objects:
        if obj.type == "MESH" and obj.laplace_deform.is_bound:
            add(obj)
    _object_count = len(bpy.data.objects)
    session.keep_only(set(_names.values()))
