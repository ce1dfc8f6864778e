"""Sweep specs: expansion to the cartesian product, stable names, precedence, and bad specs."""

from __future__ import annotations

import textwrap

import pytest

from aiml.errors import UsageError
from aiml.running.sweep.spec import MAX_NAME, load_spec, run_name


def _spec(tmp_path, text, name="s.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def test_axes_expand_to_the_cartesian_product_first_axis_slowest(tmp_path):
    spec = load_spec(
        _spec(
            tmp_path,
            """
            [sweep]
            budget = 20
            [axes]
            seed = [0, 1]
            explorer = ["expansion", "random-box"]
            "method.use_integral" = [true, false]
            """,
        )
    )
    runs = spec.expand()
    assert len(runs) == 8
    assert [r.name for r in runs[:3]] == [
        "seed=0,explorer=expansion,method.use_integral=true",
        "seed=0,explorer=expansion,method.use_integral=false",
        "seed=0,explorer=random-box,method.use_integral=true",
    ]
    assert runs[-1].axes == {"seed": 1, "explorer": "random-box", "method.use_integral": False}
    raw = runs[-1].raw
    assert raw["run"] == {"seed": 1, "budget": 20, "torch_threads": 1}
    assert raw["explorer"] == {"name": "random-box"} and raw["method"] == {"use_integral": False}
    assert spec.name == "s" and [spec.field(k) for k in spec.axes] == [
        "run.seed",
        "explorer.name",
        "method.use_integral",
    ]
    assert [r.name for r in load_spec(spec.path).expand()] == [r.name for r in runs]  # stable


def test_base_file_then_inline_base_then_axes_then_sweep_settings(tmp_path):
    (tmp_path / "conf").mkdir()
    _spec(tmp_path / "conf", "[run]\nbudget = 300\ntorch_threads = 3\n[method]\nc = 0.05\nepochs = 7\n", "base.toml")
    spec = load_spec(
        _spec(
            tmp_path,
            """
            [sweep]
            name = "mine"
            base = "conf/base.toml"
            [base.method]
            epochs = 9
            [axes]
            method.c = [0.01, 0.02]
            """,
        )
    )
    (first, second) = spec.expand()
    assert first.raw["method"] == {"c": 0.01, "epochs": 9}  # a bare dotted key is an axis too
    assert first.raw["run"] == {"budget": 300, "torch_threads": 3}  # no [sweep] budget: the base's
    assert first.name == "method.c=0.01" and second.name == "method.c=0.02" and spec.name == "mine"


def test_names_are_file_safe_and_unique(tmp_path):
    assert run_name({"plant.targets": "a b/c"}) == "plant.targets=a_b_c"
    assert run_name({"method.beta": [1.0, 2.0]}) == "method.beta=_1.0_2.0_"
    long = run_name({"inverse.note": "x" * 400})
    assert len(long) == MAX_NAME + 9 and long[:MAX_NAME] == f"inverse.note={'x' * 400}"[:MAX_NAME]
    spec = load_spec(_spec(tmp_path, '[axes]\n"inverse.note" = ["a b", "a/b"]\n'))
    names = [r.name for r in spec.expand()]
    assert len(set(names)) == 2 and all(n.startswith("inverse.note=a_b-") for n in names)


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("[axes]\nseed = 0\n", "axis 'seed' must be a list"),
        ("[axes]\nseed = []\n", "axis 'seed' is empty"),
        ("[axes]\nseed = [1, 1]\n", "lists 1 more than once"),
        ('[axes]\n"nope.x" = [1]\n', "unknown section 'nope'"),
        ("[axes]\nwhatever = [1]\n", "axis 'whatever' is not a config field"),
        ("[axes]\n\"run.out\" = ['a.h5']\n", "run.out cannot be an axis"),
        ('[axes]\n"run.torch_threads" = [1, 2]\n', "run.torch_threads cannot be an axis"),
        ('[axes]\nseed = [0]\n"run.seed" = [1]\n', "run.seed is given by two axes"),
        ("[sweep]\nname = 'x'\n", "no [axes] table"),
        ("[sweep]\nbugdet = 3\n[axes]\nseed = [0]\n", "sweep.bugdet"),
        ("[sweep]\nname = '../up'\n[axes]\nseed = [0]\n", "sweep.name"),
        ("[sweep]\nbase = 'missing.toml'\n[axes]\nseed = [0]\n", "does not exist"),
        ("[base.run]\nout = 'x.h5'\n[axes]\nseed = [0]\n", "the base sets run.out"),
        ("[base.nope]\nx = 1\n[axes]\nseed = [0]\n", "[base] has unknown section(s) ['nope']"),
        ("[extra]\n[axes]\nseed = [0]\n", "unknown table(s) ['extra']"),
        ("[axes\nseed = [0]\n", "is not valid TOML"),
    ],
)
def test_a_bad_spec_is_one_usage_error_naming_the_field(tmp_path, text, needle):
    with pytest.raises(UsageError) as info:
        load_spec(_spec(tmp_path, text))
    assert needle in str(info.value) and "\n" not in str(info.value)


def test_variants_are_named_overlays_crossed_with_the_axes(tmp_path):
    spec = load_spec(
        _spec(
            tmp_path,
            """
            [base.method]
            c = 0.02
            [variants.proposed]
            explorer.name = "fill-distance"
            [variants.random-box-no-integral]
            explorer.name = "random-box"
            method.use_integral = false
            [axes]
            seed = [0, 1]
            """,
        )
    )
    runs = spec.expand()
    assert [r.name for r in runs] == [
        "seed=0,variant=proposed",
        "seed=0,variant=random-box-no-integral",
        "seed=1,variant=proposed",
        "seed=1,variant=random-box-no-integral",
    ]
    last = runs[-1].raw
    assert last["explorer"] == {"name": "random-box"} and last["method"] == {"c": 0.02, "use_integral": False}
    assert runs[0].raw["method"] == {"c": 0.02} and runs[0].axes == {"seed": 0, "variant": "proposed"}
    assert spec.field("variant") == "variants"


def test_variants_alone_make_a_sweep_and_bad_variants_are_refused(tmp_path):
    alone = load_spec(_spec(tmp_path, "[variants.a]\nmethod.c = 0.01\n[variants.b]\nmethod.c = 0.05\n"))
    assert [r.name for r in alone.expand()] == ["variant=a", "variant=b"]
    for text, message in [
        ("[variants.a]\nbogus.c = 1\n", "unknown section"),
        ('[variants.a]\nrun.out = "x.h5"\n', "run.out"),
        ('[variants."a b"]\nmethod.c = 1\n', "variant name"),
        ('[variants.a]\nmethod.c = 1\n[axes]\nvariant = ["a"]\n', "not an axis key"),
    ]:
        with pytest.raises(UsageError, match=message):
            load_spec(_spec(tmp_path, text, name="bad.toml"))
