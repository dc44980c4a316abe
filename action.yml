# GitHub Actions composite action: validate a BOP dataset with strawberry-synth (no Blender installed).
#   - uses: OWNER/strawberry-synth@main
#     with: {dataset: data/my_bop, sample: "0.1", report: bop-report}
# Failed checks become annotations on the files and a table in the job summary; the step fails with the
# validator's exit code (1 checks failed, 2 bad input). Upload the JUnit file / the report folder as you like.
name: Validate BOP dataset (strawberry-synth)
description: Check a BOP dataset's files and annotations; JUnit XML, annotations, an optional HTML report
branding: {icon: check-circle, color: red}
inputs:
  dataset:
    description: BOP dataset folder (the one with camera.json), relative to the workspace
    required: true
  split:
    description: split to check
    default: train_pbr
  sample:
    description: check a seeded fraction (0, 1] of each scene's images
    default: "1"
  seed:
    description: seed of the sample
    default: "0"
  workers:
    description: validation processes
    default: "2"
  junit:
    description: JUnit XML file to write
    default: bop-validate.xml
  report:
    description: folder for the HTML report (index.html); empty for none
    default: ""
  python:
    description: Python (3.10-3.13) used to create the tool's virtual environment
    default: python3
outputs:
  junit:
    description: the JUnit XML file
    value: ${{ steps.validate.outputs.junit }}
  report:
    description: the HTML report's folder
    value: ${{ steps.report.outputs.report }}
runs:
  using: composite
  steps:
    - name: Install strawberry-synth (base dependencies only)
      shell: bash
      env:
        ACTION_PATH: ${{ github.action_path }}
        PYTHON: ${{ inputs.python }}
      run: |
        venv="$RUNNER_TEMP/strawberry-synth-venv"
        if [ ! -x "$venv/bin/strawberry-synth" ]; then
          "$PYTHON" -m venv "$venv"
          "$venv/bin/python" -m pip install --quiet --disable-pip-version-check "$ACTION_PATH"
        fi
        "$venv/bin/strawberry-synth" validate --help > /dev/null
    - name: Validate
      id: validate
      shell: bash
      env:
        DATASET: ${{ inputs.dataset }}
        SPLIT: ${{ inputs.split }}
        SAMPLE: ${{ inputs.sample }}
        SEED: ${{ inputs.seed }}
        WORKERS: ${{ inputs.workers }}
        JUNIT: ${{ inputs.junit }}
      run: |
        echo "junit=$JUNIT" >> "$GITHUB_OUTPUT"
        "$RUNNER_TEMP/strawberry-synth-venv/bin/strawberry-synth" validate "$DATASET" --split "$SPLIT" \
          --sample "$SAMPLE" --seed "$SEED" --workers "$WORKERS" --junit "$JUNIT" --ci github
    - name: HTML report
      id: report
      if: always()
      shell: bash
      env:
        DATASET: ${{ inputs.dataset }}
        SPLIT: ${{ inputs.split }}
        SAMPLE: ${{ inputs.sample }}
        SEED: ${{ inputs.seed }}
        WORKERS: ${{ inputs.workers }}
        REPORT: ${{ inputs.report }}
      run: |
        if [ -n "$REPORT" ] && [ -x "$RUNNER_TEMP/strawberry-synth-venv/bin/strawberry-synth" ]; then
          "$RUNNER_TEMP/strawberry-synth-venv/bin/strawberry-synth" report "$DATASET" --out "$REPORT" \
            --split "$SPLIT" --sample "$SAMPLE" --seed "$SEED" --workers "$WORKERS"
          echo "report=$REPORT" >> "$GITHUB_OUTPUT"
        fi
