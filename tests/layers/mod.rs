//! The layers the code keeps, read from the sources: the agent side never names the world, and
//! the crate's top-level modules import each other without a cycle.
//!
//! The agent side is what a naive agent may know: its motor space, its babbling, its contacts,
//! and what it builds from them (map, metric, plan, embed), plus the processes that run those
//! (mapper, planner, babbler). The world is `world` (kinematics, skin, the fused explorer); the
//! truth also reaches `eval`, `pipeline` and the truth services, which the agent side must not
//! name either. Test code (from a file's first top-level `#[cfg(test)]` on) may use the world
//! to make its data.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Source files and folders (under `src/`) of the agent side.
const AGENT_SIDE: &[&str] = &[
    "motor.rs",
    "babble.rs",
    "contacts.rs",
    "map",
    "map.rs",
    "metric",
    "metric.rs",
    "plan",
    "plan.rs",
    "embed",
    "embed.rs",
    "process/mapper.rs",
    "process/mapper",
    "process/planner.rs",
    "process/planner",
    "process/babble.rs",
    "process/plan_index.rs",
    "process/replica.rs",
    "process/replica",
];

/// What the agent side may not name: the world's modules, what reads the truth, and the
/// configuration types that describe the body.
const FORBIDDEN: &[&str] = &[
    "crate::world",
    "crate::eval",
    "crate::pipeline",
    "crate::process::collect",
    "TruthRecord",
    "TruthHeader",
    "BodySpec",
    "ArmGeometry",
    "Fingertips",
    "Shape",
];

fn src() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for entry in entries.flatten() {
        let path = entry.path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// A file's code without its tests and without comments.
fn code_of(text: &str) -> String {
    let mut code = String::new();
    for line in text.lines() {
        if line.starts_with("#[cfg(test)]") {
            break;
        }
        let line = match line.find("//") {
            Some(i) => &line[..i],
            None => line,
        };
        code.push_str(line);
        code.push('\n');
    }
    code
}

/// The names a path expression brings in after `crate::` (`crate::{a, b::c}` gives a and b).
fn crate_paths(code: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut rest = code;
    while let Some(i) = rest.find("crate::") {
        rest = &rest[i + "crate::".len()..];
        if let Some(group) = rest.strip_prefix('{') {
            // Top-level items of the group.
            let (mut depth, mut item) = (0, String::new());
            for c in group.chars() {
                match c {
                    '{' => depth += 1,
                    '}' if depth == 0 => break,
                    '}' => depth -= 1,
                    ',' if depth == 0 => {
                        out.push(item.trim().to_string());
                        item.clear();
                        continue;
                    }
                    _ => {}
                }
                item.push(c);
            }
            out.push(item.trim().to_string());
        } else {
            let path: String = rest.chars().take_while(|c| c.is_alphanumeric() || *c == '_' || *c == ':').collect();
            out.push(path);
        }
    }
    out.into_iter().filter(|p| !p.is_empty()).collect()
}

fn relative(path: &Path) -> String {
    path.strip_prefix(src()).unwrap_or(path).to_string_lossy().replace('\\', "/")
}

fn is_agent_side(rel: &str) -> bool {
    AGENT_SIDE.iter().any(|a| rel == *a || rel.starts_with(&format!("{a}/")))
}

/// Every place where an agent-side file names what it may not: (file, what).
fn agent_side_violations(root: &Path) -> Vec<(String, String)> {
    let mut files = Vec::new();
    rust_files(root, &mut files);
    let mut found = Vec::new();
    for file in files {
        let rel = relative(&file);
        if !is_agent_side(&rel) {
            continue;
        }
        let code = code_of(&std::fs::read_to_string(&file).expect("a source file reads"));
        let paths: Vec<String> = crate_paths(&code).into_iter().map(|p| format!("crate::{p}")).collect();
        for forbidden in FORBIDDEN {
            let named = if forbidden.starts_with("crate::") {
                paths.iter().any(|p| p == forbidden || p.starts_with(&format!("{forbidden}::")))
            } else {
                code.split(|c: char| !(c.is_alphanumeric() || c == '_')).any(|word| word == *forbidden)
            };
            if named {
                found.push((rel.clone(), forbidden.to_string()));
            }
        }
    }
    found
}

/// Top-level module of a file under `src/` (`map/online/flush.rs` is `map`).
fn top_module(rel: &str) -> Option<String> {
    let first = rel.split('/').next()?;
    let name = first.strip_suffix(".rs").unwrap_or(first);
    (name != "lib").then(|| name.to_string())
}

/// Which top-level module names which (outside tests).
fn module_graph(root: &Path) -> BTreeMap<String, BTreeSet<String>> {
    let mut files = Vec::new();
    rust_files(root, &mut files);
    let mut graph: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for file in files {
        let Some(from) = top_module(&relative(&file)) else { continue };
        let code = code_of(&std::fs::read_to_string(&file).expect("a source file reads"));
        let entry = graph.entry(from.clone()).or_default();
        for path in crate_paths(&code) {
            let to = path.split("::").next().unwrap_or_default().to_string();
            let is_module = root.join(&to).is_dir() || root.join(format!("{to}.rs")).is_file();
            if to != from && is_module {
                entry.insert(to);
            }
        }
    }
    graph
}

/// A cycle of the graph, if it has one, as the modules along it.
fn find_cycle(graph: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    fn visit(
        node: &str,
        graph: &BTreeMap<String, BTreeSet<String>>,
        state: &mut BTreeMap<String, u8>,
        stack: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        state.insert(node.to_string(), 1);
        stack.push(node.to_string());
        for next in graph.get(node).into_iter().flatten() {
            match state.get(next.as_str()).copied().unwrap_or(0) {
                1 => {
                    let start = stack.iter().position(|n| n == next).unwrap_or(0);
                    let mut cycle = stack[start..].to_vec();
                    cycle.push(next.clone());
                    return Some(cycle);
                }
                0 => {
                    if let Some(c) = visit(next, graph, state, stack) {
                        return Some(c);
                    }
                }
                _ => {}
            }
        }
        stack.pop();
        state.insert(node.to_string(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for node in graph.keys() {
        if state.get(node.as_str()).copied().unwrap_or(0) == 0 {
            if let Some(c) = visit(node, graph, &mut state, &mut Vec::new()) {
                return Some(c);
            }
        }
    }
    None
}

#[test]
fn the_agent_side_never_names_the_world() {
    let found = agent_side_violations(&src());
    assert!(found.is_empty(), "agent-side code names the world or the truth: {found:?}");
}

#[test]
fn top_level_modules_import_without_a_cycle() {
    let graph = module_graph(&src());
    assert!(graph.contains_key("map") && graph.contains_key("world"), "the sources were read: {graph:?}");
    assert_eq!(find_cycle(&graph), None, "import cycle among top-level modules");
}

#[test]
fn the_checks_see_what_they_look_for() {
    // The reader itself: grouped imports, nested groups, comments and tests left out.
    let code = code_of(
        "use crate::{map::KernelMap, world::{Body, Tips}};\n// crate::eval\nlet x = crate::pipeline::run;\n#[cfg(test)]\nuse crate::report;",
    );
    assert_eq!(crate_paths(&code), vec!["map::KernelMap", "world::{Body, Tips}", "pipeline::run"]);
    let mut graph = BTreeMap::new();
    graph.insert("a".to_string(), BTreeSet::from(["b".to_string()]));
    graph.insert("b".to_string(), BTreeSet::from(["c".to_string()]));
    graph.insert("c".to_string(), BTreeSet::new());
    assert_eq!(find_cycle(&graph), None);
    graph.get_mut("c").map(|c| c.insert("a".to_string()));
    assert_eq!(find_cycle(&graph), Some(vec!["a", "b", "c", "a"].into_iter().map(String::from).collect()));
}
