//! Formation expressions: exmex's parse of one `x` or `y` text with its
//! names resolved once, checked against exmex's tree form, and the same
//! text built for a vehicle count.
//!
//! exmex evaluates an expression in one of two forms. The flat form (a
//! list of numbers and operators run in priority order) is fast, but it
//! raises the priority of a commutative operator between two literal
//! numbers, and inside a function that applies the function to those two
//! alone: exmex 0.21 reads `sqrt(t + 1 + 2)` as `t + sqrt(1 + 2)`, and
//! gets `sin(t*2*PI)` and `3*sin(0.2*t + 1.5 + 0.5)` wrong too. The tree
//! form follows the text's structure and gives the right values, about 14
//! times slower. So each expression is compared with its tree at load;
//! where the two differ in a bit, the tree evaluates it. Every shipped and
//! generated formation agrees to the bit, so the flat form evaluates all
//! of them.

use std::collections::BTreeMap;

use exmex::prelude::*;
use exmex::DeepEx;

#[derive(Debug, Clone, Copy)]
pub(super) enum Var {
    T,
    I,
    N,
    Const(f64),
}

#[derive(Clone)]
enum Form {
    /// Boxed: exmex keeps its node arrays inline (~20 kB per expression).
    Flat(Box<FlatEx<f64>>),
    /// For a text the flat form reads wrongly. exmex's tree borrows its
    /// text, so the text is leaked: once per such expression loaded.
    Tree(Box<DeepEx<'static, f64>>),
}

/// A parsed expression with its variables resolved once, at load time.
#[derive(Clone)]
pub(super) struct Expr {
    pub(super) src: String,
    form: Form,
    vars: Vec<Var>,
    /// The names with a fixed value (constants, `pi`, `tau`), kept to
    /// build the expression for a vehicle count (`Expr::for_count`).
    fixed: Vec<(String, f64)>,
    /// The count written into the expression, if one is.
    count: Option<usize>,
}

impl std::fmt::Debug for Expr {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:?}", self.src)
    }
}

/// The variables of `names` (exmex's alphabetical order), or the first
/// name that is none of `t`, `i`, `n` and `fixed`.
fn resolve<'a>(
    names: impl IntoIterator<Item = &'a String>,
    fixed: &dyn Fn(&str) -> Option<f64>,
) -> Result<Vec<Var>, String> {
    names
        .into_iter()
        .map(|name| match name.as_str() {
            "t" => Ok(Var::T),
            "i" => Ok(Var::I),
            "n" => Ok(Var::N),
            other => fixed(other)
                .map(Var::Const)
                .ok_or_else(|| other.to_string()),
        })
        .collect()
}

/// Eight slots of `n` by eight times over two minutes, where two forms of
/// one expression are compared.
fn samples(n: usize) -> impl Iterator<Item = (f64, usize)> {
    (0..8usize).flat_map(move |s| {
        let i = s * n.saturating_sub(1) / 7;
        (0..8).map(move |k| (k as f64 * 15.7 + s as f64 * 0.05, i))
    })
}

fn same_bits(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
}

impl Expr {
    /// The text compiled for formations of `n` vehicles (`n` only chooses
    /// the slots the flat and tree forms are compared at).
    pub(super) fn compile(
        src: &str,
        constants: &BTreeMap<String, f64>,
        n: usize,
    ) -> Result<Expr, String> {
        if src.trim().is_empty() {
            return Err("empty expression".into());
        }
        let flat = exmex::parse::<f64>(src).map_err(|e| format!("cannot parse `{src}`: {e}"))?;
        let lookup = |name: &str| match name {
            "pi" => Some(std::f64::consts::PI),
            "tau" => Some(std::f64::consts::TAU),
            other => constants.get(other).copied(),
        };
        let vars = resolve(flat.var_names(), &lookup).map_err(|other| {
            format!(
                "unknown name `{other}` in `{src}` (use t, i, n, pi, tau or a key of [constants])"
            )
        })?;
        let fixed = (flat.var_names().iter().zip(&vars))
            .filter_map(|(name, v)| match v {
                Var::Const(c) => Some((name.clone(), *c)),
                _ => None,
            })
            .collect();
        let expr = Expr {
            src: src.to_string(),
            form: Form::Flat(Box::new(flat)),
            vars,
            fixed,
            count: None,
        };
        let Ok(tree) = DeepEx::<f64>::parse(src) else {
            return Ok(expr);
        };
        let Ok(tree_vars) = resolve(tree.var_names(), &lookup) else {
            return Ok(expr);
        };
        let tree_at = |t: f64, i: usize| {
            let vals = values(&tree_vars, t, i, n);
            tree.eval(&vals).unwrap_or(f64::NAN)
        };
        if samples(n).all(|(t, i)| same_bits(expr.eval(t, i, n), tree_at(t, i))) {
            return Ok(expr);
        }
        let text: &'static str = Box::leak(src.to_string().into_boxed_str());
        match DeepEx::<f64>::parse(text) {
            Ok(tree) => Ok(Expr {
                form: Form::Tree(Box::new(tree)),
                vars: tree_vars,
                ..expr
            }),
            Err(_) => Ok(expr),
        }
    }

    /// The same expression for `n` vehicles, with `n` and every fixed name
    /// written into it as numbers, so exmex folds what does not depend on
    /// `t` or `i` once instead of at every sample (a 250-slot figure-eight
    /// then evaluates in about 60% of the time). Where a number written in
    /// makes exmex order the operations differently (see the module's
    /// comment: then most samples differ, some only in the last bits, some
    /// grossly), the general expression is kept; the samples compared
    /// decide.
    pub(super) fn for_count(&self, n: usize) -> Expr {
        let general = match self.count {
            None => self.clone(),
            // It compiled once from the same text and constants.
            Some(_) => match Expr::compile(&self.src, &self.fixed.iter().cloned().collect(), n) {
                Ok(g) => g,
                Err(_) => return self.clone(),
            },
        };
        general.specialised(n).unwrap_or(general)
    }

    /// `for_count` of a general flat expression (None: keep the general).
    fn specialised(&self, n: usize) -> Option<Expr> {
        if self.count.is_some() || matches!(self.form, Form::Tree(_)) {
            return None;
        }
        let mut values: Vec<(&str, f64)> = vec![("n", n as f64)];
        values.extend(self.fixed.iter().map(|(k, v)| (k.as_str(), *v)));
        let flat = exmex::parse::<f64>(&substitute(&self.src, &values)).ok()?;
        let fixed = |name: &str| self.fixed.iter().find(|(k, _)| k == name).map(|(_, v)| *v);
        let special = Expr {
            src: self.src.clone(),
            vars: resolve(flat.var_names(), &fixed).ok()?,
            form: Form::Flat(Box::new(flat)),
            fixed: self.fixed.clone(),
            count: Some(n),
        };
        samples(n)
            .all(|(t, i)| same_bits(self.eval(t, i, n), special.eval(t, i, n)))
            .then_some(special)
    }

    pub(super) fn eval(&self, t: f64, i: usize, n: usize) -> f64 {
        debug_assert!(
            self.count.is_none_or(|c| c == n),
            "`{}` built for {:?} vehicles, evaluated for {n}",
            self.src,
            self.count
        );
        // Few variables: a small stack array avoids an allocation per call.
        let mut buf = [0.0f64; 16];
        let mut heap;
        let vals: &mut [f64] = if self.vars.len() <= buf.len() {
            fill(&mut buf[..self.vars.len()], &self.vars, t, i, n);
            &mut buf[..self.vars.len()]
        } else {
            heap = values(&self.vars, t, i, n);
            &mut heap
        };
        // exmex only fails on a wrong variable count, which compile() rules out.
        match &self.form {
            Form::Flat(f) => f.eval(vals).unwrap_or(f64::NAN),
            Form::Tree(d) => d.eval(vals).unwrap_or(f64::NAN),
        }
    }
}

fn fill(out: &mut [f64], vars: &[Var], t: f64, i: usize, n: usize) {
    for (slot, v) in out.iter_mut().zip(vars) {
        *slot = match v {
            Var::T => t,
            Var::I => i as f64,
            Var::N => n as f64,
            Var::Const(c) => *c,
        };
    }
}

fn values(vars: &[Var], t: f64, i: usize, n: usize) -> Vec<f64> {
    let mut v = vec![0.0; vars.len()];
    fill(&mut v, vars, t, i, n);
    v
}

/// `src` with every whole name of `values` replaced by its value as a
/// parenthesised decimal (exmex reads no exponents; Rust's `Display` of an
/// f64 writes none and reads back to the same bits).
fn substitute(src: &str, values: &[(&str, f64)]) -> String {
    let word = |c: char| c.is_alphanumeric() || c == '_' || c == '.';
    let mut out = String::with_capacity(src.len() * 2);
    let mut rest = src;
    while let Some(c) = rest.chars().next() {
        let len = if word(c) {
            rest.find(|c: char| !word(c)).unwrap_or(rest.len())
        } else {
            c.len_utf8()
        };
        let (token, tail) = rest.split_at(len);
        match values.iter().find(|(k, _)| *k == token) {
            Some((_, v)) => out.push_str(&format!("({v})")),
            None => out.push_str(token),
        }
        rest = tail;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::super::{Formation, FormationSet, Kind, SetName};
    use super::*;

    fn exprs(f: &Formation) -> Vec<&Expr> {
        match &f.kind {
            Kind::Parametric { x, y } => vec![x, y],
            Kind::PerSlot(v) => v.iter().flat_map(|(x, y)| [x, y]).collect(),
            Kind::Keyframes { .. } => vec![],
        }
    }

    /// Each expression of `f` against the general one from its text, at
    /// every slot and 40 times over two minutes; the expressions built for
    /// the count.
    fn differences(f: &Formation) -> Vec<String> {
        let n = f.vehicles;
        let mut out = vec![];
        for e in exprs(f) {
            let fixed = e.fixed.iter().cloned().collect();
            let general = Expr::compile(&e.src, &fixed, n).unwrap();
            for i in 0..n {
                for k in 0..40 {
                    let t = k as f64 * 3.05;
                    let (a, b) = (general.eval(t, i, n), e.eval(t, i, n));
                    if a.to_bits() != b.to_bits() {
                        out.push(format!(
                            "{} n={n} `{}` i={i} t={t}: {a} vs {b}",
                            f.name, e.src
                        ));
                    }
                }
            }
        }
        out
    }

    #[test]
    fn a_count_written_in_gives_the_general_values_to_the_bit() {
        let mut problems = vec![];
        for set in [SetName::Train, SetName::Test] {
            for f in &FormationSet::embedded(set).unwrap().formations {
                problems.extend(differences(f));
            }
        }
        let generated = crate::core::generate::generated_set("gen:all:1000:30");
        for f in &generated.unwrap().unwrap().formations {
            problems.extend(differences(f));
        }
        for f in &FormationSet::embedded(SetName::Swarm).unwrap().formations {
            for n in [f.counts.0.max(2), 5, 16, 61, 250] {
                let g = f.with_vehicles(n).unwrap();
                problems.extend(differences(&g));
                // The shapes a large swarm flies evaluate with their count
                // written in (a third faster to a half).
                for e in exprs(&g) {
                    if e.count != Some(n) {
                        problems.push(format!("{} n={n}: `{}` kept general", f.name, e.src));
                    }
                }
            }
        }
        assert!(problems.is_empty(), "{}", problems.join("\n"));
    }

    #[test]
    fn a_text_exmex_would_associate_differently_keeps_the_general_expression() {
        let consts = BTreeMap::from([("c".to_string(), 0.1)]);
        // With `c` a number, exmex adds `i*2` and `c*i` first.
        let e = Expr::compile("t + i*2 + c*i", &consts, 7)
            .unwrap()
            .for_count(7);
        assert_eq!(e.count, None);
        let e = Expr::compile("c*t + i*2", &consts, 7).unwrap().for_count(7);
        assert_eq!(e.count, Some(7));
        assert_eq!(e.vars.len(), 2, "only t and i are left");
        // Built again for another count from the text, not from the last.
        let again = e.for_count(9);
        assert_eq!(again.count, Some(9));
        let general = Expr::compile("c*t + i*2", &consts, 9).unwrap();
        assert_eq!(
            again.eval(3.3, 4, 9).to_bits(),
            general.eval(3.3, 4, 9).to_bits()
        );
    }

    #[test]
    fn texts_the_flat_form_reads_wrongly_get_their_written_values() {
        let text = "vehicles = 2\n[parametric]\nx = \"sqrt(t + 1 + 2) + i\"\ny = \"3*sin(0.2*t + 1.5 + 0.5)*sin(t*2*PI)\"\n";
        let f = Formation::from_toml_str("f.toml", "f", text).unwrap();
        for k in 0..50 {
            let t = k as f64 * 0.3;
            for i in 0..2 {
                let p = f.position(i, t);
                let x = (t + 3.0f64).sqrt() + i as f64;
                let y = 3.0 * (0.2 * t + 2.0f64).sin() * (t * 2.0 * std::f64::consts::PI).sin();
                assert!(
                    (p.x - x).abs() < 1e-12 && (p.y - y).abs() < 1e-12,
                    "t={t}: {p:?} vs ({x}, {y})"
                );
            }
        }
        let flat = exmex::parse::<f64>("sqrt(t + 1 + 2)").unwrap();
        assert!(
            (flat.eval(&[1.5]).unwrap() - 4.5f64.sqrt()).abs() > 0.1,
            "exmex's flat form reads this right now: the tree is no longer needed for it"
        );
    }

    #[test]
    fn substitution_replaces_whole_names_and_brackets_values() {
        let got = substitute("n*sin(n2) + pin - n", &[("n", 250.0), ("pin", -0.5)]);
        assert_eq!(got, "(250)*sin(n2) + (-0.5) - (250)");
        assert_eq!(substitute("c^2", &[("c", 1e-7)]), "(0.0000001)^2");
    }
}
