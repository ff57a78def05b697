import subprocess
import sys

from calgraph.estimation import mapmerge as mm


def test_public_names_resolve_and_the_package_imports_without_gtsam():
    assert sorted(mm.__all__) == sorted(mm._PUBLIC)
    for name in mm.__all__:
        assert getattr(mm, name) is not None, name
    code = (
        "import sys, calgraph.datasets, calgraph.estimation.mapmerge as mm; mm.LocalMap; mm.MatchConfig; "
        "print('gtsam' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"
