"""What the orchestrator imports to validate a scenario: the law's modules (``controller.law`` must
load) but not scipy, which only the controller service and the design use (controller_service.lapack:
imported on first use). scipy.linalg alone is ~29 MB of resident memory and ~0.25 s of start-up."""
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_loading_the_paper_scenario_loads_its_law_but_not_scipy():
    code = ("import sys; from scenarios.schema import load_scenario; "
            "s = load_scenario('scenarios/paper_disturbed.yaml'); "
            "print(s.controller.law, 'controller_service.laws.rd2' in sys.modules, 'scipy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    law, law_loaded, scipy_loaded = out.stdout.split()
    assert law_loaded == "True", f"the law {law} was not loaded to validate the scenario"
    assert scipy_loaded == "False", "validating a scenario imported scipy"
