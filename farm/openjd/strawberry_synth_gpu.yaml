# Open Job Description job template, GPU variant: like strawberry_synth.yaml, but the Render step asks the
# scheduler for a host with a GPU (amount.worker.gpu) and renders with the best GPU backend Cycles reports.
# Runs unchanged on AWS Deadline Cloud; locally with openjd-cli:
#   openjd run farm/openjd/strawberry_synth_gpu.yaml --step Merge --run-dependencies \
#     -p ConfigFile=$PWD/configs/quickstart.yaml -p OutputDir=$PWD/out/farm -p SceneCount=8 \
#     -p Shards=4 -p ShardIndices=0-3
specificationVersion: 'jobtemplate-2023-09'
name: strawberry-synth {{Param.SceneCount}} scenes (GPU)
parameterDefinitions:
- name: ConfigFile
  type: PATH
  objectType: FILE
  dataFlow: IN
  description: Generator YAML config.
- name: OutputDir
  type: PATH
  objectType: DIRECTORY
  dataFlow: OUT
  description: Shards go to OutputDir/shards/N, the merged dataset to OutputDir/dataset.
- name: SceneCount
  type: INT
  minValue: 1
  default: 8
- name: Shards
  type: INT
  minValue: 1
  default: 4
- name: ShardIndices
  type: STRING
  default: "0-3"
  description: Task range 0-(Shards-1); OpenJD has no arithmetic, so give it with Shards.
- name: RenderDevice
  type: STRING
  default: auto
  allowedValues: [auto, cuda, optix, hip, oneapi, metal]
  description: Cycles backend (render.device); auto = the best GPU Cycles reports, else the CPU.
- name: Python
  type: STRING
  default: python
  description: A Python with strawberry-synth installed (or a venv's python).
steps:
- name: Render
  hostRequirements:
    amounts:
    - name: amount.worker.gpu
      min: 1
  parameterSpace:
    taskParameterDefinitions:
    - name: Shard
      type: INT
      range: "{{Param.ShardIndices}}"
  script:
    actions:
      onRun:
        command: '{{Param.Python}}'
        args: ['-m', 'generator', 'generate', '--config', '{{Param.ConfigFile}}',
               '--out', '{{Param.OutputDir}}/shards/{{Task.Param.Shard}}',
               '--scenes', '0:{{Param.SceneCount}}', '--shard', '{{Task.Param.Shard}}/{{Param.Shards}}',
               '--set', 'render.device={{Param.RenderDevice}}', '--quiet']
- name: Merge
  dependencies:
  - dependsOn: Render
  script:
    actions:
      onRun:
        command: '{{Param.Python}}'
        args: ['-c', 'import glob, sys; from generator.cli import main; sys.exit(main(["merge", sys.argv[1]] + sorted(glob.glob(sys.argv[2]))))',
               '{{Param.OutputDir}}/dataset', '{{Param.OutputDir}}/shards/*']
