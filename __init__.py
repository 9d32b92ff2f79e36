"""Participating Media: fog, smoke, clouds and skies with classic real-time methods,
each measured against a reference. Registration only; see operators/ and core/."""


def register():
    from . import operators

    operators.register()


def unregister():
    from . import operators

    operators.unregister()
