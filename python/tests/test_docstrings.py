"""help() text on every function, class, method and property of carpus.fit, carpus.analysis, carpus.cohort and the
registration part of carpus.kinematics (pybind11's signature line alone does not count)."""
import inspect
import re

import pytest

import carpus
from carpus import analysis, cohort, fit
from carpus import kinematics as kin

REGISTRATION = ["register_surface", "RegistrationResult", "RegistrationReference"]


def described(doc, name):
    """pybind11's __doc__ is its generated signature line, then the docstring given to def() (for an
    overload set: "Overloaded function." and numbered signatures, each followed by its docstring).
    True when some docstring text is there."""
    lines = (doc or "").splitlines()[1:]
    numbered = re.compile(rf"^\d+\. {re.escape(name)}\(")
    return any(l.strip() and l.strip() != "Overloaded function." and not numbered.match(l) for l in lines)


def test_the_check_sees_a_bare_signature():
    assert not described("foo(self: x, a: int) -> float\n", "foo") and not described(None, "foo")
    assert described("foo(a) -> float\n\nWhat foo does.", "foo")


def public_members(module, names=None):
    for name in names or [n for n in dir(module) if not n.startswith("_")]:
        yield name, getattr(module, name)


@pytest.mark.parametrize("module, names", [(fit, None), (analysis, None), (kin, REGISTRATION), (cohort, None)],
                         ids=["fit", "analysis", "registration", "cohort"])
def test_every_member_is_documented(module, names):
    missing = []
    for name, obj in public_members(module, names):
        if inspect.isclass(obj):
            if not (obj.__doc__ or "").strip():
                missing.append(name)
            for attr, member in vars(obj).items():
                if attr.startswith("_"):
                    continue
                if isinstance(member, property):  # no signature line: the docstring itself
                    ok = bool((member.__doc__ or "").strip())
                else:
                    ok = described(member.__doc__, attr)
                if not ok:
                    missing.append(f"{name}.{attr}")
        elif callable(obj):
            if not described(obj.__doc__, name):
                missing.append(name)
    assert not missing, f"undocumented: {missing}"
    assert module.__doc__ and len(module.__doc__) > 40
