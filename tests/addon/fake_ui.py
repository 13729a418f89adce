"""Stand-ins for what a Blender window gives an operator (context, events, the operator instance itself), so
that invoke() and modal() can be driven headless: plain objects with the attributes the operators use."""

import inspect
import time
from types import SimpleNamespace

import bpy


class FakeProperties:
    def __init__(self, names):
        self._set = set(names)

    def is_property_set(self, name):
        return name in self._set


class FakeOperator:
    """The operator class's methods bound to a plain object holding the properties the caller set (the others
    are filled from the scene, as on a real operator)."""

    def __init__(self, cls, **props):
        self._cls = cls
        self.properties = FakeProperties(props)
        self.reports = []
        for name, value in props.items():
            setattr(self, name, value)

    def __getattr__(self, name):  # what the instance does not hold: the class's, bound to this object
        value = getattr(self._cls, name)
        if isinstance(inspect.getattr_static(self._cls, name), (staticmethod, classmethod)):
            return value
        if callable(value) and not isinstance(value, type) and hasattr(value, "__get__"):
            return value.__get__(self)
        return value

    def report(self, level, text):
        self.reports.append((next(iter(level)), text))

    def texts(self, level=None):
        return [t for lv, t in self.reports if level is None or lv == level]


class FakeWindowManager:
    def __init__(self):
        self.timers, self.handlers, self.progress = [], [], []

    def event_timer_add(self, time_step, window=None):
        timer = SimpleNamespace(time_step=time_step, window=window)
        self.timers.append(timer)
        return timer

    def event_timer_remove(self, timer):
        self.timers.remove(timer)

    def modal_handler_add(self, operator):
        self.handlers.append(operator)
        return True

    def progress_begin(self, low, high):
        self.progress.append(("begin", low, high))

    def progress_update(self, value):
        self.progress.append(("update", value))

    def progress_end(self):
        self.progress.append(("end",))


class FakeWorkspace:
    def __init__(self):
        self.status = []

    def status_text_set(self, text):
        self.status.append(text)


class FakeArea:
    def __init__(self):
        self.redraws = 0

    def tag_redraw(self):
        self.redraws += 1


def fake_context(source, *targets):
    """A context with the source active and the targets selected (the real scene and view layer)."""
    return SimpleNamespace(window_manager=FakeWindowManager(), workspace=FakeWorkspace(), area=FakeArea(), window=None,
                           scene=bpy.context.scene, view_layer=bpy.context.view_layer, mode="OBJECT",
                           active_object=source, selected_objects=[source, *targets])


def event(kind, value="NOTHING"):
    return SimpleNamespace(type=kind, value=value)


def run_modal(op, context, timeout=300.0):
    """Send TIMER events until the operator stops running; returns its last result."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        result = op.modal(context, event("TIMER"))
        if result != {"PASS_THROUGH"} and result != {"RUNNING_MODAL"}:
            return result
        time.sleep(0.02)
    raise AssertionError("the background solve did not finish")
