//! Parameter studies: sharding and merging are exact, the cluster files run as written,
//! a stopped study resumes, and bad specs are refused whole before any work.

use std::path::{Path, PathBuf};

use super::{interreflect, scene_file, small_corner_text};

const LAYOUT: &str = "Honeycomb(pitch: 0.0115, columns: 6, rows: 10)";

/// A 12-point study (3 coatings x 4 LED counts per wall) on a small corner, two methods.
fn study_spec(dir: &tempfile::TempDir) -> PathBuf {
    let scene = small_corner_text().replace(LAYOUT, "Even(count: 60)");
    scene_file(dir, "corner.ron", &scene);
    let target = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/targets/camera.png");
    let spec = format!(
        r#"Study(
    name: "test",
    scene: "corner.ron",
    parameters: [
        Parameter(path: "material.r_min", values: [0.2, 0.4, (0.3, 0.4, 0.5)]),
        Parameter(
            name: "LEDs per wall",
            paths: ["leds[0].layout.count", "leds[1].layout.count"],
            range: Range(from: 10, to: 100, steps: 4),
        ),
    ],
    targets: ["{}"],
    methods: ["projection", "proposed"],
)"#,
        target.display()
    );
    scene_file(dir, "study.ron", &spec)
}

/// `study.csv` as rows of cells.
fn rows(dir: &Path) -> Vec<Vec<String>> {
    csv::ReaderBuilder::new()
        .has_headers(false)
        .from_path(dir.join("study.csv"))
        .unwrap()
        .records()
        .map(|r| r.unwrap().iter().map(String::from).collect())
        .collect()
}

/// Asserts two `study.csv` files hold the same rows: text cells equal, numbers within 1e-9
/// (the wall time, the last column, excepted).
fn assert_same_rows(a: &[Vec<String>], b: &[Vec<String>], what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: row count");
    assert_eq!(a[0], b[0], "{what}: header");
    let time = a[0].iter().position(|c| c == "time_s").unwrap();
    for (k, (ra, rb)) in a.iter().zip(b).enumerate().skip(1) {
        assert_eq!(ra.len(), rb.len(), "{what}: row {k}");
        for (c, (x, y)) in ra.iter().zip(rb).enumerate() {
            if c == time {
                continue;
            }
            match (x.parse::<f64>(), y.parse::<f64>()) {
                (Ok(x), Ok(y)) => {
                    assert!((x - y).abs() <= 1e-9, "{what}: row {k} col {c}: {x} vs {y}")
                }
                _ => assert_eq!(x, y, "{what}: row {k} col {c}"),
            }
        }
    }
}

fn record(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("study.json")).unwrap()).unwrap()
}

fn run_ok(args: &[&str]) -> String {
    let (ok, stdout, stderr) = interreflect(args);
    assert!(ok, "interreflect {args:?} failed: {stderr}");
    stdout
}

/// Copies the files of `from` and of its folders one level down into `to`.
fn copy_folder(from: &Path, to: &Path) {
    for entry in std::fs::read_dir(from).unwrap() {
        let path = entry.unwrap().path();
        let target = to.join(path.file_name().unwrap());
        if path.is_dir() {
            copy_folder(&path, &target);
        } else {
            std::fs::create_dir_all(to).unwrap();
            std::fs::copy(&path, &target).unwrap();
        }
    }
}

#[test]
fn shards_merge_to_the_unsharded_study_row_for_row() {
    let dir = tempfile::tempdir().unwrap();
    let spec = study_spec(&dir);
    let spec = spec.to_str().unwrap();
    let whole = dir.path().join("whole");
    let (ok, _, stderr) = interreflect(&["study", spec, "--out", whole.to_str().unwrap()]);
    assert!(ok, "{stderr}");
    // No terminal here: a line per point shows the progress instead of the bar.
    assert!(
        stderr.contains("point 0 done (1 of 12 in this run")
            && stderr.contains("point 11 done (12 of 12 in this run"),
        "{stderr}"
    );
    let all = rows(&whole);
    assert_eq!(all.len(), 1 + 12 * 2, "12 points x 1 target x 2 methods");
    // Only the material and the LEDs change: one form factor operator for all 12 points.
    assert_eq!(record(&whole)["operators_built"], 1);
    // The LED count really changed the scene: proposed differs between 10 and 100 LEDs.
    let proposed: Vec<f64> = all[1..]
        .iter()
        .filter(|r| r[4] == "proposed")
        .map(|r| r[5].parse().unwrap())
        .collect();
    assert!((proposed[0] - proposed[3]).abs() > 1e-3, "{proposed:?}");
    for file in [
        "best.ron",
        "heatmap.png",
        "mse_material_r_min.png",
        "mse_leds_per_wall.png",
    ] {
        assert!(whole.join(file).is_file(), "{file}");
    }
    // best.ron is the point with the lowest mean proposed MSE, and a scene that builds.
    let best = record(&whole)["best"]["point"].as_u64().unwrap() as usize;
    let lowest = (0..12)
        .min_by(|&a, &b| proposed[a].total_cmp(&proposed[b]))
        .unwrap();
    assert_eq!(best, lowest);
    run_ok(&["check", whole.join("best.ron").to_str().unwrap()]);

    let mut shards = Vec::new();
    for i in 0..3 {
        let out = dir.path().join(format!("shard_{i}"));
        run_ok(&[
            "study",
            spec,
            "--shard",
            &format!("{i}/3"),
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_eq!(rows(&out).len(), 1 + 4 * 2, "shard {i}: every third point");
        shards.push(out.to_str().unwrap().to_string());
    }
    let merged = dir.path().join("merged");
    let mut args = vec!["study", "merge"];
    args.extend(shards.iter().map(String::as_str));
    args.extend(["--out", merged.to_str().unwrap()]);
    run_ok(&args);
    assert_same_rows(&all, &rows(&merged), "merged shards");
    assert_eq!(record(&merged)["best"], record(&whole)["best"]);
    // The merged folder holds the points as the unsharded run does: a run of the study
    // into it resumes every point.
    let points = merged.join("points");
    let point_file = |folder: &Path, point: usize| -> serde_json::Value {
        let path = folder.join(format!("points/{point:05}.json"));
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap()
    };
    for point in 0..12 {
        let (mine, theirs) = (point_file(&merged, point), point_file(&whole, point));
        assert_eq!(mine["fingerprint"], theirs["fingerprint"], "point {point}");
        let rows = mine["rows"].as_array().unwrap();
        assert_eq!(rows.len(), theirs["rows"].as_array().unwrap().len());
        assert!(rows.iter().all(|r| r["point"] == point), "point {point}");
    }
    let resumed = dir.path().join("resumed");
    copy_folder(&merged, &resumed);
    run_ok(&["study", spec, "--out", resumed.to_str().unwrap()]);
    assert_eq!(record(&resumed)["points_resumed"], 12);
    assert_same_rows(&all, &rows(&resumed), "resumed from the merge");
    // Merged again into the same folder, which by then holds a point file of another
    // study: it goes, this study's stay.
    std::fs::write(
        points.join("00002.json"),
        r#"{"fingerprint":"0123456789abcdef","rows":[]}"#,
    )
    .unwrap();
    std::fs::write(
        points.join("00099.json"),
        r#"{"fingerprint":"0123456789abcdef","rows":[]}"#,
    )
    .unwrap();
    run_ok(&args);
    assert!(points.join("00002.json").is_file());
    assert!(!points.join("00099.json").exists());
    assert_same_rows(&all, &rows(&merged), "merged again");
    // A shard missing or given twice is refused.
    let (ok, _, stderr) = interreflect(&[
        "study",
        "merge",
        &shards[0],
        &shards[1],
        "--out",
        "/tmp/never",
    ]);
    assert!(!ok && stderr.contains("in no shard"), "{stderr}");
    let (ok, _, stderr) = interreflect(&[
        "study",
        "merge",
        &shards[0],
        &shards[0],
        &shards[1],
        &shards[2],
        "--out",
        "/tmp/never",
    ]);
    assert!(!ok && stderr.contains("point 0 is in both"), "{stderr}");
    // A shard's study.json edited by hand is refused by what does not hold together.
    let edited = dir.path().join("edited");
    for (k, shard) in shards.iter().enumerate() {
        let copy = edited.join(format!("shard_{k}"));
        std::fs::create_dir_all(&copy).unwrap();
        std::fs::copy(Path::new(shard).join("study.json"), copy.join("study.json")).unwrap();
    }
    let edit = |change: &dyn Fn(&mut serde_json::Value)| {
        let path = edited.join("shard_0/study.json");
        let mut json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        change(&mut json);
        std::fs::write(&path, json.to_string()).unwrap();
        let dirs: Vec<String> = (0..3)
            .map(|k| {
                edited
                    .join(format!("shard_{k}"))
                    .to_str()
                    .unwrap()
                    .to_string()
            })
            .collect();
        interreflect(&[
            "study",
            "merge",
            &dirs[0],
            &dirs[1],
            &dirs[2],
            "--out",
            dir.path().join("never").to_str().unwrap(),
        ])
    };
    let (ok, _, stderr) = edit(&|json| json["rows"][1]["point"] = 999_999.into());
    assert!(
        !ok && stderr.contains("shard_0/study.json")
            && stderr.contains("rows[1] is of point 999999"),
        "{stderr}"
    );
    let (ok, _, stderr) = edit(&|json| {
        json["rows"][1]["point"] = 0.into();
        json["points"][0]["values"] = serde_json::json!([]);
    });
    assert!(
        !ok && stderr.contains("points[0] has 0 values for the 2 parameters"),
        "{stderr}"
    );
    let (ok, _, stderr) = edit(&|json| {
        json["points"][0]["values"] = serde_json::json!([0.2, 10]);
        json["objective"] = "nonexistent".into();
    });
    assert!(
        !ok && stderr.contains("objective `nonexistent` is not among the methods"),
        "{stderr}"
    );
    // A valid scene, but not the one the other shards' points were simulated on.
    let (ok, _, stderr) = edit(&|json| {
        json["objective"] = record(Path::new(&shards[1]))["objective"].clone();
        json["scene"]["material"]["r_max"] = serde_json::json!([0.7, 0.7, 0.7]);
    });
    assert!(
        !ok && stderr.contains("shard_0/study.json")
            && stderr.contains("base scene, parameters or points were edited"),
        "{stderr}"
    );
    // A point's value changed to another the study could have had: found by the digest
    // too, in the shard that was edited.
    let (ok, _, stderr) = edit(&|json| {
        json["scene"]["material"]["r_max"] =
            record(Path::new(&shards[1]))["scene"]["material"]["r_max"].clone();
        json["points"][1]["values"][0] = 0.3.into();
    });
    assert!(
        !ok && stderr.contains("shard_0/study.json") && stderr.contains("were edited"),
        "{stderr}"
    );
    let (ok, _, stderr) = edit(&|json| {
        json["points"][1] = record(Path::new(&shards[1]))["points"][1].clone();
        json["rows"][0]["ssim"] = 2.5.into();
    });
    assert!(
        !ok && stderr.contains("rows[0] holds an SSIM outside [-1, 1]"),
        "{stderr}"
    );
    // Point 0's `proposed` row replaced by a copy of its `projection` row: the counts
    // hold, but one method is there twice and the other not at all.
    let (ok, _, stderr) = edit(&|json| {
        json["rows"][0]["ssim"] = record(Path::new(&shards[0]))["rows"][0]["ssim"].clone();
        json["rows"][1] = json["rows"][0].clone();
    });
    assert!(
        !ok && stderr.contains("shard_0/study.json")
            && stderr.contains("point 0's rows are not one per target and method"),
        "{stderr}"
    );
    // A shard of the same study run from a spec with another objective: the best point
    // would depend on which shard is named first.
    let (ok, _, stderr) = edit(&|json| {
        json["rows"][1] = record(Path::new(&shards[0]))["rows"][1].clone();
        json["objective"] = "projection".into();
    });
    assert!(
        !ok && stderr.contains("come from different specs"),
        "{stderr}"
    );
    // Without its digest, an edit would go unseen.
    let (ok, _, stderr) = edit(&|json| {
        json["objective"] = record(Path::new(&shards[0]))["objective"].clone();
        json.as_object_mut().unwrap().remove("content_digest");
    });
    assert!(
        !ok && stderr.contains("shard_0/study.json") && stderr.contains("no `content_digest`"),
        "{stderr}"
    );
    assert!(!dir.path().join("never").exists());

    // A stopped study resumes: points it had finished are taken as written (even a
    // corrupted one is recomputed), the rest computed, the rows the same.
    let points = whole.join("points");
    for k in 6..12 {
        std::fs::remove_file(points.join(format!("{k:05}.json"))).unwrap();
    }
    std::fs::write(points.join("00002.json"), "{ truncated").unwrap();
    // Rows that do not belong to their file: point 3's results copied as point 4's, and
    // point 5's with their point changed to 1 (it gave point 1 two sets of rows).
    std::fs::copy(points.join("00003.json"), points.join("00004.json")).unwrap();
    let relabelled = std::fs::read_to_string(points.join("00005.json"))
        .unwrap()
        .replace("\"point\":5,", "\"point\":1,");
    assert!(relabelled.contains("\"point\":1,"), "{relabelled}");
    std::fs::write(points.join("00005.json"), relabelled).unwrap();
    run_ok(&["study", spec, "--out", whole.to_str().unwrap()]);
    assert_eq!(record(&whole)["points_resumed"], 3);
    assert_same_rows(&all, &rows(&whole), "resumed");
}

/// The env entries of a Kubernetes container as (name, value).
fn container_env(container: &yaml_rust2::Yaml) -> Vec<(String, String)> {
    container["env"]
        .as_vec()
        .map(|env| {
            env.iter()
                .map(|e| {
                    (
                        e["name"].as_str().unwrap().to_string(),
                        e["value"].as_str().unwrap().to_string(),
                    )
                })
                .collect()
        })
        .unwrap_or_default()
}

/// Runs a container's command locally with its env, overridden by `env`.
fn run_container(container: &yaml_rust2::Yaml, env: &[(&str, String)]) {
    let command: Vec<&str> = container["command"]
        .as_vec()
        .unwrap()
        .iter()
        .map(|c| c.as_str().unwrap())
        .collect();
    let mut process = std::process::Command::new(command[0]);
    process.args(&command[1..]);
    for (name, value) in container_env(container) {
        process.env(name, value);
    }
    for (name, value) in env {
        process.env(name, value);
    }
    let status = process.status().unwrap();
    assert!(status.success(), "{command:?}");
}

#[test]
fn the_slurm_and_kubernetes_files_run_a_study_and_merge_it() {
    let dir = tempfile::tempdir().unwrap();
    let spec = study_spec(&dir);
    let whole = dir.path().join("whole");
    run_ok(&[
        "study",
        spec.to_str().unwrap(),
        "--out",
        whole.to_str().unwrap(),
    ]);
    let expected = rows(&whole);
    let binary = env!("CARGO_BIN_EXE_interreflect");

    // Slurm: array tasks 0..3, then the merge step.
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("contrib/slurm/study.sbatch");
    let slurm = dir.path().join("slurm");
    let sbatch = |task: Option<&str>, extra: &[&str]| {
        let mut command = std::process::Command::new("bash");
        command
            .arg(&script)
            .arg(&spec)
            .arg(&slurm)
            .arg("3")
            .args(extra)
            .env("INTERREFLECT", binary);
        if let Some(task) = task {
            command.env("SLURM_ARRAY_TASK_ID", task);
        }
        assert!(
            command.status().unwrap().success(),
            "task {task:?} {extra:?}"
        );
    };
    for task in ["0", "1", "2"] {
        sbatch(Some(task), &[]);
    }
    sbatch(None, &["merge"]);
    assert_same_rows(&expected, &rows(&slurm.join("merged")), "slurm");

    // Kubernetes: the Indexed Job's pods 0..completions, then the merge Job.
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("contrib/k8s/study-job.yaml"),
    )
    .unwrap();
    let documents = yaml_rust2::YamlLoader::load_from_str(&text).unwrap();
    let indexed = documents
        .iter()
        .find(|d| d["spec"]["completionMode"].as_str() == Some("Indexed"))
        .expect("an Indexed Job");
    let completions = indexed["spec"]["completions"].as_i64().unwrap();
    let shard = &indexed["spec"]["template"]["spec"]["containers"][0];
    let shards_env = container_env(shard)
        .into_iter()
        .find(|(n, _)| n == "SHARDS")
        .unwrap()
        .1;
    assert_eq!(
        shards_env,
        completions.to_string(),
        "SHARDS must equal completions"
    );
    let merge = documents
        .iter()
        .find(|d| d["metadata"]["name"].as_str() == Some("interreflect-study-merge"))
        .expect("the merge Job");
    let k8s = dir.path().join("k8s");
    let env = |index: Option<i64>| {
        let mut env = vec![
            ("STUDY_SPEC", spec.display().to_string()),
            ("STUDY_OUT", k8s.display().to_string()),
            ("INTERREFLECT", binary.to_string()),
        ];
        if let Some(i) = index {
            env.push(("JOB_COMPLETION_INDEX", i.to_string()));
        }
        env
    };
    for index in 0..completions {
        run_container(shard, &env(Some(index)));
    }
    run_container(
        &merge["spec"]["template"]["spec"]["containers"][0],
        &env(None),
    );
    assert_same_rows(&expected, &rows(&k8s.join("merged")), "kubernetes");
}

#[test]
fn bad_specs_are_refused_whole_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let good = std::fs::read_to_string(study_spec(&dir)).unwrap();
    let out = dir.path().join("out");
    let cases = [
        (
            good.replace("material.r_min", "material.r_mni"),
            vec!["parameters[0].path", "material.r_mni", "no field `r_mni`"],
        ),
        (
            // A name with an escape sequence, which the terminal would act on.
            good.replace("name: \"LEDs per wall\"", "name: \"LEDs\u{1b}[2J\""),
            vec!["parameters[1].name", "control or invisible character"],
        ),
        (
            // 0.9 is above r_max (0.8): the scene refuses it, naming the point and field.
            good.replace("values: [0.2, 0.4,", "values: [0.2, 0.9,"),
            vec!["point 4", "material.r_min = 0.9", "material.r_min"],
        ),
        (
            good.replace("steps: 4", "steps: 0"),
            vec!["parameters[1].range.steps", "empty range"],
        ),
        (
            good.replace("values: [0.2, 0.4, (0.3, 0.4, 0.5)]", "values: []"),
            vec!["parameters[0].values", "is empty"],
        ),
        (
            good.replace("leds[1].layout.count", "leds[2].layout.count"),
            vec!["leds[2].layout.count", "index 2 is past its end"],
        ),
        (
            good.replace("from: 10,", "from: 10.5,"),
            vec![
                "parameters[1] = 10.5",
                "leds[0].layout.count",
                "whole number",
            ],
        ),
        (
            good.replace("\"proposed\"]", "\"proposd\"]"),
            vec!["methods[1]", "no method called `proposd`"],
        ),
        // Specs whose results could not be told apart.
        (
            good.replace("\"proposed\"]", "\"projection\"]"),
            vec!["methods[1]", "`projection` is listed twice"],
        ),
        (
            good.replace(
                "            name: \"LEDs per wall\",\n",
                "            name: \"material.r_min\",\n",
            ),
            vec![
                "parameters[1]",
                "`material.r_min` names an earlier parameter",
            ],
        ),
        (
            // A column of its own twice over in study.csv: a reader would take either.
            good.replace(
                "            name: \"LEDs per wall\",\n",
                "            name: \"mse\",\n",
            ),
            vec![
                "parameters[1].name",
                "`mse` is one of study.csv's own columns",
            ],
        ),
        (
            good.replace(
                "            name: \"LEDs per wall\",\n",
                "            name: \" \",\n",
            ),
            vec!["parameters[1].name", "is empty"],
        ),
        (
            good.replace(
                "paths: [\"leds[0].layout.count\", \"leds[1].layout.count\"]",
                "paths: [\"leds[0].layout.count\", \"material.r_min\"]",
            ),
            vec![
                "parameters[1].path",
                "`material.r_min` is varied by an earlier",
            ],
        ),
        (
            good.replace(
                "Parameter(path: \"material.r_min\",",
                "Parameter(path: \"material.r_min\", paths: [\"material.sensitivity\"],",
            ),
            vec!["parameters[0]", "give `path` or `paths`, not both"],
        ),
        (
            // `material` holds `material.r_min`: the later would undo the earlier.
            good.replace(
                "paths: [\"leds[0].layout.count\", \"leds[1].layout.count\"]",
                "paths: [\"leds[0].layout.count\", \"material\"]",
            ),
            vec![
                "parameters[1].path",
                "`material` is varied by an earlier parameter (`material.r_min`, through `material.r_min`)",
            ],
        ),
        (
            good.replace(
                "paths: [\"leds[0].layout.count\", \"leds[1].layout.count\"]",
                "paths: [\"leds[0].layout.count\", \"leds[0].layout.count\"]",
            ),
            vec![
                "parameters[1].paths[1]",
                "sets `leds[0].layout.count` again",
            ],
        ),
        (
            good.replace("values: [0.2, 0.4,", "values: [0.2, 0.2,"),
            vec!["parameters[0].values[1]", "repeats values[0]"],
        ),
        (
            // Told apart as written, one scene built: a grey and its three channels.
            good.replace("values: [0.2, 0.4,", "values: [(0.2, 0.2, 0.2), 0.2,"),
            vec![
                "point 4 (material.r_min = 0.2,",
                "builds the same scene as point 0 (material.r_min = (0.2, 0.2, 0.2),",
            ],
        ),
        (
            // A range narrower than its twelve significant digits.
            good.replace("from: 10, to: 100,", "from: 10, to: 10.0000000000001,"),
            vec!["builds the same scene as point 0"],
        ),
        (
            good.replace("from: 10, to: 100,", "from: 10, to: 10,"),
            vec![
                "parameters[1].range",
                "are both 10, so its 4 steps are one value",
            ],
        ),
        (
            // JSON, which points are stored in, has no NaN: it would become `null`.
            good.replace("values: [0.2, 0.4,", "values: [0.2, NaN,"),
            vec!["parameters[0].values[1]", "`NaN` is not a finite number"],
        ),
        (
            // Two points of 10^4 values each: refused before a scene is built.
            good.replace("steps: 4", "steps: 100000").replace(
                "values: [0.2, 0.4, (0.3, 0.4, 0.5)]",
                "range: Range(from: 0.2, to: 0.4, steps: 100000)",
            ),
            vec!["points", "10000000000 points (100000 x 100000)"],
        ),
    ];
    let targets = good
        .lines()
        .find(|line| line.trim_start().starts_with("targets: ["))
        .unwrap();
    let listed = targets
        .trim_start()
        .trim_start_matches("targets: [")
        .trim_end_matches(',')
        .trim_end_matches(']');
    let twice = targets.replace(listed, &format!("{listed}, {listed}"));
    let mut cases = cases.to_vec();
    cases.push((
        good.replace(targets, &twice),
        vec!["targets[1]", "would both be called `camera`"],
    ));
    for (k, (text, expected)) in cases.iter().enumerate() {
        let spec = scene_file(&dir, &format!("bad{k}.ron"), text);
        let (ok, _, stderr) = interreflect(&[
            "study",
            spec.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(!ok, "case {k} ran");
        for e in expected {
            assert!(stderr.contains(e), "case {k}: `{e}` not in: {stderr}");
        }
        assert!(!out.exists(), "case {k}: the output directory was made");
    }
}

#[test]
fn a_folder_of_points_no_study_made_is_left_alone() {
    let dir = tempfile::tempdir().unwrap();
    let spec = study_spec(&dir);
    let out = dir.path().join("out");
    let notes = out.join("points/00001.json");
    std::fs::create_dir_all(notes.parent().unwrap()).unwrap();
    std::fs::write(&notes, "my notes").unwrap();
    let (ok, _, stderr) = interreflect(&[
        "study",
        spec.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(
        !ok && stderr.contains("was not made by a study"),
        "{stderr}"
    );
    assert_eq!(std::fs::read_to_string(&notes).unwrap(), "my notes");
    // A study's own points folder with a folder where a point goes: refused before any
    // point runs, the folder left.
    std::fs::remove_dir_all(out.join("points")).unwrap();
    let shard = |shard: &str| {
        interreflect(&[
            "study",
            spec.to_str().unwrap(),
            "--shard",
            shard,
            "--out",
            out.to_str().unwrap(),
        ])
    };
    let (ok, _, stderr) = shard("1/12");
    assert!(ok, "{stderr}");
    let in_the_way = out.join("points/00000.json");
    std::fs::create_dir(&in_the_way).unwrap();
    let (ok, _, stderr) = shard("0/12");
    assert!(!ok && stderr.contains("00000.json: a folder"), "{stderr}");
    assert!(in_the_way.is_dir());
    // More shards than points: every one is refused (the first too, which would hold a
    // point), not only those that would be written empty.
    for shard in ["12/13", "0/13"] {
        let (ok, _, stderr) = interreflect(&[
            "study",
            spec.to_str().unwrap(),
            "--shard",
            shard,
            "--out",
            dir.path().join("empty").to_str().unwrap(),
        ]);
        assert!(
            !ok && stderr.contains("some of 13 shards would hold none"),
            "{shard}: {stderr}"
        );
        assert!(!dir.path().join("empty").exists());
    }
}

#[test]
fn the_shipped_studies_are_valid() {
    let folder = Path::new(env!("CARGO_MANIFEST_DIR")).join("studies");
    let mut found = 0;
    for entry in std::fs::read_dir(&folder).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "ron") {
            let spec = interreflect::study::spec::load(&path)
                .unwrap_or_else(|e| panic!("{}: {e:#}", path.display()));
            assert!(!spec.points.is_empty());
            found += 1;
        }
    }
    assert!(found >= 5, "quick plus the four design questions");
    let quick = interreflect::study::spec::load(&folder.join("quick.ron")).unwrap();
    assert!(quick.points.len() >= 12);
}

#[test]
fn what_is_odd_at_some_points_is_warned_about_once_naming_them() {
    let dir = tempfile::tempdir().unwrap();
    scene_file(&dir, "corner.ron", &small_corner_text());
    let target = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/targets/camera.png");
    let spec = scene_file(
        &dir,
        "loose.ron",
        &format!(
            r#"Study(
    name: "loose",
    scene: "corner.ron",
    parameters: [Parameter(path: "solver.tolerance", values: [1e-6, 0.01, 0.02])],
    targets: ["{}"],
    methods: ["projection"],
)"#,
            target.display()
        ),
    );
    let out = dir.path().join("out");
    let (ok, _, stderr) = interreflect(&[
        "study",
        spec.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    // The two points' warnings differ in their figures alone: one line for both, in the
    // first one's words.
    let line = "at 2 of 3 points (1, 2): solver.tolerance: 0.01 is loose";
    assert_eq!(stderr.matches(line).count(), 1, "{line} in: {stderr}");
    assert!(
        stderr.contains("(the figures are point 1's; they differ between the points)"),
        "{stderr}"
    );
    assert_eq!(stderr.matches("is loose").count(), 1, "{stderr}");
}
