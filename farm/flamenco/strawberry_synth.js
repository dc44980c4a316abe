// Flamenco custom job type: render dataset shards on the farm's workers, then merge them.
// Install: copy this file into the Manager's "scripts" folder (flamenco-manager/scripts/) and restart it.
// Workers need a Python with strawberry-synth installed (set "python" below, e.g. a venv's bin/python).

const JOB_TYPE = {
  label: "Strawberry Synth dataset",
  description: "Synthetic BOP data for 6D strawberry pose: shards in parallel, then a merge.",
  settings: [
    { key: "config", type: "string", subtype: "file_path", required: true, description: "Generator YAML config" },
    { key: "output_dir", type: "string", subtype: "dir_path", required: true, description: "Output folder" },
    { key: "scenes", type: "int32", default: 8, required: true, description: "Number of scenes" },
    { key: "shards", type: "int32", default: 4, required: true, description: "Parallel shard tasks" },
    { key: "device", type: "string", default: "auto", required: true,
      choices: ["auto", "cpu", "cuda", "optix", "hip", "oneapi", "metal"],
      description: "Cycles render device (auto: the best GPU Cycles reports, else the CPU)" },
    { key: "python", type: "string", default: "python", required: true, description: "Python with strawberry-synth" },
  ],
};

function compileJob(job) {
  const s = job.settings;
  const renderTasks = [];
  for (let i = 0; i < s.shards; i++) {
    const task = author.Task(`shard-${i}`, "misc");
    task.addCommand(author.Command("exec", {
      exe: s.python,
      args: ["-m", "generator", "generate", "--config", s.config, "--out", `${s.output_dir}/shards/${i}`,
             "--scenes", `0:${s.scenes}`, "--shard", `${i}/${s.shards}`,
             "--set", `render.device=${s.device}`, "--quiet"],
    }));
    job.addTask(task);
    renderTasks.push(task);
  }
  const shardDirs = [];
  for (let i = 0; i < s.shards; i++) shardDirs.push(`${s.output_dir}/shards/${i}`);
  const merge = author.Task("merge", "misc");
  merge.addCommand(author.Command("exec", {
    exe: s.python,
    args: ["-m", "generator", "merge", `${s.output_dir}/dataset`].concat(shardDirs),
  }));
  for (const t of renderTasks) merge.addDependency(t);
  job.addTask(merge);
}
