use super::*;

fn env_of<'a>(vars: &'a [(&'a str, &'a str)]) -> impl Fn(&str) -> Option<String> + 'a {
    move |k| {
        vars.iter()
            .find(|(n, _)| *n == k)
            .map(|(_, v)| v.to_string())
    }
}

#[test]
fn the_flag_comes_first_and_is_checked() {
    let slurm = [(SLURM_INDEX, "3"), (SLURM_COUNT, "4")];
    let s = resolve(Some("1/2"), &env_of(&slurm)).unwrap();
    assert_eq!(s, Some(Shard { index: 1, count: 2 }));
    let e = resolve(Some("2/2"), &env_of(&[])).unwrap_err();
    assert_eq!(
        e.to_string(),
        "--shard 2/2: K is out of range (allowed 0..=1 for N = 2; 0-based)"
    );
    for bad in ["2/2", "1", "a/2", "0/0", "-1/3", "1/2/3"] {
        let e = resolve(Some(bad), &env_of(&[])).unwrap_err();
        assert!(e.to_string().starts_with("--shard"), "{e}");
    }
    assert_eq!(resolve(None, &env_of(&[])).unwrap(), None);
}

#[test]
fn slurm_and_indexed_jobs_give_the_shard() {
    let s = resolve(None, &env_of(&[(SLURM_INDEX, "3"), (SLURM_COUNT, "4")])).unwrap();
    assert_eq!(s, Some(Shard { index: 3, count: 4 }));
    // A task re-submitted alone (`--array=5`): its count from RCAAPF_SHARD_COUNT.
    let v = [(SLURM_INDEX, "5"), (SLURM_COUNT, "1"), (K8S_COUNT, "16")];
    assert_eq!(
        resolve(None, &env_of(&v)).unwrap(),
        Some(Shard {
            index: 5,
            count: 16
        })
    );
    let e = resolve(None, &env_of(&[(SLURM_INDEX, "5"), (SLURM_COUNT, "1")])).unwrap_err();
    assert_eq!(
        e.to_string(),
        "SLURM_ARRAY_TASK_ID: 5 is out of range (allowed 0..=0)"
    );
    let v = [(K8S_INDEX, "0"), (K8S_COUNT, "7")];
    assert_eq!(
        resolve(None, &env_of(&v)).unwrap(),
        Some(Shard { index: 0, count: 7 })
    );
    let e = resolve(None, &env_of(&[(SLURM_INDEX, "4"), (SLURM_COUNT, "4")])).unwrap_err();
    assert_eq!(
        e.to_string(),
        "SLURM_ARRAY_TASK_ID: 4 is out of range (allowed 0..=3)"
    );
    let e = resolve(None, &env_of(&[(K8S_INDEX, "1")])).unwrap_err();
    assert!(e.to_string().contains("RCAAPF_SHARD_COUNT"), "{e}");
    let e = resolve(None, &env_of(&[(K8S_INDEX, "x"), (K8S_COUNT, "2")])).unwrap_err();
    assert!(e.to_string().starts_with("JOB_COMPLETION_INDEX"), "{e}");
    let e = resolve(None, &env_of(&[(K8S_INDEX, "0"), (K8S_COUNT, "0")])).unwrap_err();
    assert!(e.to_string().starts_with("RCAAPF_SHARD_COUNT: 0"), "{e}");
}

#[test]
fn a_torn_last_line_is_dropped() {
    assert_eq!(complete_lines("a\nb\nc").collect::<Vec<_>>(), ["a", "b"]);
    assert_eq!(complete_lines("a\n").collect::<Vec<_>>(), ["a"]);
    assert_eq!(complete_lines("torn").count(), 0);
}

#[test]
fn outputs_sit_beside_the_csv_or_in_the_shard_directory() {
    let o = Outputs::new(Path::new("out/faults.csv"), "faults", None);
    assert_eq!(o.manifest, Path::new("out/faults.manifest.json"));
    assert_eq!(o.rows, Path::new("out/faults.rows.jsonl"));
    let o = Outputs::new(
        Path::new("out"),
        "table1",
        Some(Shard { index: 2, count: 7 }),
    );
    assert_eq!(o.csv, Path::new("out/table1-shard-2-of-7.csv"));
    assert_eq!(
        o.manifest,
        Path::new("out/table1-shard-2-of-7.manifest.json")
    );
}
