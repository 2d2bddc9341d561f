"""OpenFOAM dictionaries as OpenFOAM reads them (io/readers/openfoam/dictionaries.py): what
foamlib parses is kept, and what it leaves as text (includes, macros, regex keywords, input modes,
removals) is evaluated; code is never run."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from foamlib import FoamFile

from vfbubbles.core.frames import FrameError
from vfbubbles.io.readers.openfoam.dictionaries import Dictionary, etc_dirs, read_dictionary

FIXTURES = Path(__file__).resolve().parent / "data" / "openfoam"
HEADER = "FoamFile { version 2.0; format ascii; class dictionary; object d; }\n"


@pytest.fixture
def case(tmp_path) -> Path:
    """An empty case folder with constant/ and system/."""
    for sub in ("constant", "system"):
        (tmp_path / "case" / sub).mkdir(parents=True)
    return tmp_path / "case"


def write(path: Path, body: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(HEADER + body)
    return path


def read(case: Path, body: str, name: str = "constant/d") -> Dictionary:
    return read_dictionary(write(case / name, body), case)


def plain(value):
    """A Dictionary (and what it holds) as plain Python values, for comparing with foamlib."""
    if isinstance(value, Dictionary | dict):
        return {k: plain(value[k]) for k in value}
    if isinstance(value, list):
        return [plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if type(value) is tuple:
        return tuple(plain(v) for v in value)
    if hasattr(value, "dimensions"):  # foamlib's Dimensioned compares by identity
        return ("dimensioned", plain(value.value), tuple(value.dimensions), value.name)
    return value


def fixture_dictionaries() -> list[Path]:
    """Every dictionary of the fixtures' constant/ folders with nothing for us to evaluate."""
    out = []
    for f in sorted(FIXTURES.glob("*/constant/*")):
        if f.is_file() and not any(c in f.read_text(errors="replace") for c in "#$"):
            out.append(f)
    return out


@pytest.mark.parametrize(
    "path", fixture_dictionaries(), ids=lambda p: f"{p.parent.parent.name}/{p.name}"
)
def test_a_dictionary_without_directives_reads_as_foamlib_parses_it(path):
    d = read_dictionary(path, path.parent.parent)
    assert plain(d) == plain(FoamFile(path).as_dict())


def test_regex_keywords_match_after_literal_ones_the_last_pattern_first(case):
    d = read(case, '"(mixture|air)" { M 28.9; }\nwater { M 18; }\n"wat.*" { M 1; }\n'
                   '"(air|N2)" { M 28; }\n')  # fmt: skip
    assert d.sub("mixture").number("M") == 28.9
    assert d.sub("air").number("M") == 28  # the later pattern wins
    assert d.sub("water").number("M") == 18  # the literal keyword first
    assert d.sub("waters").number("M") == 1
    with pytest.raises(FrameError, match=r"constant/d: entry nitrogen is missing"):
        d.need("nitrogen")
    with pytest.raises(FrameError, match=r"constant/d: entry mixture/rho is missing"):
        d.sub("mixture").need("rho")


def test_includes_are_read_in_place_from_inside_the_case(case):
    write(case / "constant" / "inc", "a 1; sub { b 2; }\n")
    write(case / "constant" / "deep" / "inc2", "c 3;\n")
    write(case / "system" / "inc3", "e 5;\n")
    d = read(case, 'a 0;\n#include "inc"\nx $a;\nsub { #include "deep/inc2"\n }\n'
                   '#include "$FOAM_CASE/system/inc3"\n#include "<constant>/deep/inc2"\n'
                   '#includeIfPresent "missing"\n#sinclude "missing"\n')  # fmt: skip
    assert d["a"] == 1 and d["x"] == 1  # the include replaced a; x sees the included value
    assert plain(d["sub"]) == {"b": 2, "c": 3}  # included into the sub-dictionary, merged
    assert d["e"] == 5 and d["c"] == 3
    with pytest.raises(FrameError, match=r"constant/nothing: no such file"):
        read(case, '#include "nothing"\n')


@pytest.mark.parametrize("target", ["/etc/hostname", "../../outside", "$HOME/x", "~/x"])
def test_an_include_outside_the_case_and_etc_is_refused(case, target):
    (case.parent / "outside").write_text(HEADER + "a 1;\n")
    with pytest.raises(FrameError, match=r"constant/d: .*(outside the case|only \$FOAM_CASE)"):
        read(case, f'#include "{target}"\n')


def test_a_link_out_of_the_case_is_refused(case):
    (case.parent / "secret").write_text(HEADER + "a 1;\n")
    os.symlink(case.parent / "secret", case / "constant" / "link")
    with pytest.raises(FrameError, match="outside the case"):
        read(case, '#include "link"\n')


def test_include_etc_reads_openfoams_etc_only(case, tmp_path):
    etc = tmp_path / "etc"
    write(etc / "caseDicts" / "defaults", "rho 1000; nu 1e-06;\n")
    d = read_dictionary(write(case / "constant" / "d", '#includeEtc "caseDicts/defaults"\nnu 2e-06;\n'),
                        case, etc=(etc,))  # fmt: skip
    assert d["rho"] == 1000 and d["nu"] == 2e-06
    with pytest.raises(FrameError, match=r"#includeEtc .*nothing.*no such file in OpenFOAM's etc"):
        read_dictionary(write(case / "constant" / "e", '#includeEtc "nothing"\n'), case, etc=(etc,))


@pytest.mark.skipif(not etc_dirs(), reason="no OpenFOAM etc folder installed")
def test_include_etc_of_the_installed_openfoam(case):
    found = [e for e in etc_dirs() if (e / "caseDicts" / "setConstraintTypes").is_file()]
    if not found:
        pytest.skip("the installed etc has no caseDicts/setConstraintTypes")
    d = read(case, 'internalField uniform 0.5;\n'
                   'boundaryField { #includeEtc "caseDicts/setConstraintTypes"\n }\n')  # fmt: skip
    patches = d.sub("boundaryField")
    assert patches.sub("empty").word("type") == "empty"
    assert patches.sub("cyclicACMI")["value"] == 0.5  # its $internalField, from the top


def test_an_include_loop_is_refused(case):
    write(case / "constant" / "a", '#include "b"\n')
    write(case / "constant" / "b", '#include "a"\n')
    with pytest.raises(FrameError, match="includes itself"):
        read_dictionary(case / "constant" / "a", case)


def test_macros_are_expanded_from_the_entries_before_them(case):
    d = read(case, "rhoW 1000;\nsub { a 1; b { c 2; } }\n"
                   "water { rho $rhoW; c $sub.b.c; a $:sub.a; up $..rhoW; slash $/sub/b/c;\n"
                   "        copy { $sub; extra 3; } }\n"
                   "list (1 $rhoW 3);\ndims [1 -3 0 0 0 0 0] $rhoW;\nwhole $sub;\n"
                   "alpha.air 0.5;\ndotted $alpha.air;\n")  # fmt: skip
    w = d.sub("water")
    assert (w["rho"], w["c"], w["a"], w["up"], w["slash"]) == (1000, 2, 1, 1000, 2)
    assert plain(w["copy"]) == {"a": 1, "b": {"c": 2}, "extra": 3}
    assert d["list"] == [1, 1000, 3]
    assert d.number("dims") == 1000  # [dimensions] value: the value
    assert plain(d["whole"]) == {"a": 1, "b": {"c": 2}}
    assert d["dotted"] == 0.5  # a keyword holding a dot is found as written first
    for body, name in (("b $a;\na 1;\n", r"\$a"), ("s { x 1; }\ny $s.z;\n", r"\$s\.z")):
        with pytest.raises(FrameError, match=rf"constant/d: {name} is undefined"):
            read(case, body)
    d = read(case, "s { x $.top; }\ntop 1;\n")  # in a sub-dictionary: refused when asked for
    assert d["top"] == 1
    with pytest.raises(FrameError, match=r"constant/d: \$\.top is undefined"):
        d["s"]


def test_a_macro_sees_only_what_is_read_before_it(case):
    with pytest.raises(FrameError, match=r"\$later is undefined"):
        read(case, "a $later;\nlater 1;\n")
    write(case / "constant" / "inc", "x 1;\n")
    d = read(case, '#include "inc"\ny $x;\nx 2;\n')
    assert (d["y"], d["x"]) == (1, 2)  # as OpenFOAM: y took x's value when it was read
    with pytest.raises(FrameError, match=r"\$x is undefined .*foamlib keeps only the last"):
        read(case, "x 1;\ny $x;\nx 2;\n")  # OpenFOAM gives y = 1: refused, not read as 2


def test_input_modes(case):
    write(case / "constant" / "base", "a 1; sub { x 1; y 1; }\n")
    merge = read(case, '#include "base"\nsub { y 2; z 2; }\na 2;\n')
    assert plain(merge) == {"a": 2, "sub": {"x": 1, "y": 2, "z": 2}}
    over = read(case, '#include "base"\n#inputMode overwrite\nsub { y 2; }\n')
    assert plain(over["sub"]) == {"y": 2}
    keep = read(case, '#include "base"\n#inputMode protect\nsub { y 2; }\na 2;\n')
    assert plain(keep) == {"a": 1, "sub": {"x": 1, "y": 1}}
    back = read(case, '#include "base"\n#inputMode protect\n#inputMode default\na 2;\n')
    assert back["a"] == 2
    with pytest.raises(FrameError, match=r"a is given again under #inputMode error"):
        read(case, '#include "base"\n#inputMode error\na 2;\n')
    with pytest.raises(FrameError, match=r"#inputMode 'sideways'"):
        read(case, "#inputMode sideways\n")
    with pytest.raises(FrameError, match="written twice in one file under #inputMode protect"):
        read(case, "#inputMode protect\na 1;\na 2;\n")  # foamlib keeps only the last a


def test_remove(case):
    d = read(case, 'a 1; b 2; c 3; alpha.air 1; alpha.water 2; keep 4;\n'
                   '#remove a\n#remove (b c)\n#remove "alpha.*"\n')  # fmt: skip
    assert plain(d) == {"keep": 4}


@pytest.mark.parametrize(
    ("body", "name", "why"),
    [("a 1;\nb #calc \"$a + 1\";\n", "#calc", "it compiles and runs code"),
     ("a 1;\nb #codeStream { code #{ os << 1; #}; };\n", "#codeStream", "it compiles and runs code"),
     ("a 1;\nb #eval #{ 2 * $a #};\n", "#eval", "expressions are not evaluated")],
)  # fmt: skip
def test_code_is_never_run_and_what_it_computes_is_refused_when_asked_for(case, body, name, why):
    d = read(case, body)
    assert d["a"] == 1 and "b" in d  # the rest of the file reads
    with pytest.raises(FrameError, match=rf"constant/d: entry b: {name} is not read \({why}"):
        d["b"]


def test_a_coded_function_object_does_not_stop_the_control_dict(case):
    d = read(case, "application interFoam;\nfunctions { f { type coded; codeWrite\n"
                   "#{ Info<< \"}\" << endl; #};\n } }\n", "system/controlDict")  # fmt: skip
    assert d.word("application") == "interFoam"
    with pytest.raises(FrameError, match=r"\(where it stands\): #codeStream is not read"):
        read(case, '#codeStream { code #{ os << "a 1;"; #}; }\n')


def test_code_in_a_comment_is_no_code_and_other_directives_are_named(case):
    assert read(case, '// b #calc "1 + 1";\n/* #codeStream */ a 1;\n')["a"] == 1
    with pytest.raises(FrameError, match=r"directive #ifeq is not read"):
        read(case, "#ifeq 1 1\n")
    with pytest.raises(FrameError, match=r"directive #ifdef is not read"):
        read(case, "a 1;\n#ifdef a\n")
    assert read(case, '#includeFunc "residuals"\na 1;\n')["a"] == 1  # a function object
