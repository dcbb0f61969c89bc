"""One-line explanations of the disagreements (the EXPLAIN tables)."""

EXPLAIN = {
    ("13", "Euler-Lagrange y equation", "derived"):
        "gravity sign: with y up dP/dy_R = +(M + m) g, the paper writes -(M + m) g",
    ("18", "Euler-Lagrange y equation", "derived"):
        "gravity term -(M - m) g: wrong sign and M - m for M + m (should be +(M + m) g)",
    ("18", "Euler-Lagrange y equation", "Eq 13"):
        "Eq 18 restates Eq 13 with (M - m) g in place of (M + m) g",
    ("14", "Euler-Lagrange theta equation", "derived"):
        "extra terms m L3 thd (-xdot sin + ydot cos): they occur in d/dt dL/dthd and in "
        "dL/dth and cancel; the paper keeps them",
    ("14", "Euler-Lagrange theta equation", "Eq 19"):
        "Eq 14 = Eq 19 + m L3 thd (-xdot sin + ydot cos); the paper drops these via Eq 16",
    ("14 (text)", "last row of Eq 14 claimed = 0", "derived"):
        "not zero in general: it is m L3 thd times the cart velocity across the link; "
        "it is zero in the derived Eq 14 only because it cancels, not because it vanishes",
    ("16", "constraint -xdot_R sin th + ydot_R cos th = 0", "derived"):
        "false constraint: the rigid link fixes the payload velocity along the link to the "
        "cart's, not to 0; the derived model has no such constraint (3 free DOF)",
    ("16", "body-frame transverse load velocity = 0", "derived"):
        "the load velocity along the link (the body frame's second axis) equals the cart's "
        "velocity along the link, which is not 0 in general",
    ("20", "G(q)", "derived"):
        "G2 = (M + m) g missing (gravity dropped from the y equation) and G3 = m g L3 cos(th) "
        "instead of m g L3 sin(th)",
    ("20", "M qdd + C + G - tau", "derived"):
        "inherits G: no (M + m) g in row 2, cos for sin in row 3",
    ("20", "M qdd + C + G - tau", "Eqs 17-19"):
        "inconsistent with Eqs 17-19: row 2 has no -(M - m) g, row 3 has cos(th) where Eq 19 "
        "has sin(th)",
    ("20", "G3", "Eq 19"):
        "Eq 19's gravity term is m g L3 sin(th), Eq 20's G3 is m g L3 cos(th)",
    ("22", "M11", "derived"):
        "typo (M L3 sin th)^2 for (m L3 sin th)^2",
    ("22", "M23", "derived"):
        "cos(th) for sin(th): the minor deleting row 2, column 3 is (M + m) m L3 sin(th)",
    ("22", "M_ij (all nine)", "minors of Eq 20 matrix"):
        "M11 and M23 are not the sub-determinants of the Eq 20 matrix (M11 typo, M23 cos)",
    ("22", "M23 vs M32", "Eq 22"):
        "M(q) is symmetric so M23 = M32; the printed M23 has cos where M32 has sin",
    ("22", "det M", "derived"):
        "inherits the M11 typo: (M + m) M11 + m L3 cos M13 is right with the true minors",
    ("22", "det M", "det of Eq 20 matrix"):
        "inherits the M11 typo; the expansion formula itself is right",
    ("22", "M(q)^-1", "derived"):
        "inherits the M11 and M23 typos and det M",
    ("23", "qdd", "derived"):
        "inherits M11, M23, det M, the missing G2 and G3 = m g L3 cos",
    ("24", "drift", "derived"):
        "inherits M11, M23, det M, the missing G2 and G3 = m g L3 cos",
    ("24", "input matrix", "derived"):
        "extra 1/det M factor (printed twice: in front and in every entry) plus the "
        "inherited M11, M23, det M",
    ("24", "input matrix (structure, definitions of Eqs 20-22)", "derived"):
        "extra factor 1/det M: the 1/det M in front and in every entry is applied twice",
    ("24", "input matrix", "Eq 23"):
        "Eq 24's input matrix is Eq 23's divided once more by det M",
    ("24", "input matrix", "Eq 25"):
        "Eq 25 drops Eq 24's extra 1/det M (Eq 25 is the right one)",
    ("25", "f(x)", "derived"):
        "inherits M11, M23, det M, the missing G2 and G3 = m g L3 cos",
    ("25", "g(x)", "derived"):
        "inherits the M11, M23 typos and det M",
    ("26", "shape of g(x)", "derived"):
        "g(x) is printed as 6 x 1; with two inputs it is 6 x 2",
    ("28", "theta = atan(ydot_R / xdot_R)", "derived"):
        "follows from the false Eq 16; the derived model allows any theta at any cart "
        "velocity (counterexample: cart at rest, payload swinging)",
    ("28", "order of h6 in Y", "Eq 28"):
        "x6 = d/dt atan(ydot/xdot) needs the second derivatives of Y, not h6(Y, Ydot)",
    ("31", "order of u in Y", "Eqs 28-30"):
        "u needs thdd = d^2/dt^2 atan(ydot/xdot), i.e. Y up to order 3, not (Y, Ydot)",
    ("2.2", "flat output Y = (x_R, y_R)", "derived"):
        "not a flat output: Y(t) = const is compatible with a payload swinging at any "
        "amplitude, so theta is not a function of Y and its derivatives",
    ("30", "u from pseudo-inverse", "Eq 25"):
        "Eq 30 with Eq 24's G-tilde applied to Eq 25's accelerations returns det M * u: "
        "the extra 1/det M of Eq 24",
    ("72", "f2", "derived"): "inherits Eq 25 (M11, det M, missing G2, G3 cos)",
    ("76", "f4", "derived"): "inherits Eq 25 (M23, det M, missing G2, G3 cos)",
    ("79", "f6", "derived"): "inherits Eq 25 (M23, det M, G3 cos)",
}

_PARTIAL_EXPLAIN = {
    ("M11", "derived"): "-(M L3)^2 sin cos: the derivative of the true M11 is "
                        "-2 (m L3)^2 sin cos (factor 2 and M for m)",
    ("M11", "printed"): "missing factor 2: d/dth of -(M L3 sin)^2 is -2 (M L3)^2 sin cos",
    ("M23", "printed"): "derivative of (M + m) m L3 sin (the true M23), not of the printed "
                        "(M + m) m L3 cos",
    ("G3", "printed"): "derivative of m g L3 sin (the true G3), not of the printed "
                       "m g L3 cos",
}

_APPENDIX_EXPLAIN = {
    "74": "dM11/dx_i multiplies C2 where dM21/dx_i belongs",
    "75": "the -(m L3 sin x5) M13 term lacks the factor dx5/dx_i: it appears for every i, "
          "not only i = 5",
    "81": "sign of dM13/dx_i C1: f6num = -M13 C1 + ..., so its derivative has -dM13 C1",
}
_INHERITS = ("inherits the printed model's errors (M11, M23, det M, G) and the printed "
             "partials")


# --- Sections 2 additions, 3-6 ---------------------------------------------------------
_G_DEF = ("the template is right for the named quantities, but the paper's own G (Eq 20, "
          "named G = [0, 0, G3] after Eq 22) has no G2 = (M + m) g and G3 = m g L3 cos: the "
          "printed formula inherits both")
EXPLAIN.update({
    ("23", "qdd (structure, definitions of Eqs 20-22)", "derived"): _G_DEF,
    ("24", "drift (structure, definitions of Eqs 20-22)", "derived"): _G_DEF,
    ("25", "f(x) (structure, definitions of Eqs 20-22)", "derived"): _G_DEF,
    ("13", "Euler-Lagrange y equation", "Eq 10 applied to Eq 8"):
        "Eq 10 applied to the paper's own Eq 8 (P = +(M + m) g y_R) gives +(M + m) g",
    ("14", "Euler-Lagrange theta equation", "Eq 11 applied to Eq 8"):
        "Eq 11 applied to Eq 8 cancels m L3 thd (-xdot sin + ydot cos); Eq 14 keeps it",
    ("2.2 (text)", "sin(theta) = 0 implies theta = 0", "solutions in (-pi, pi]"):
        "sin(theta) = 0 also has theta = pi (payload straight up, an unstable equilibrium)",
    ("22 (text)", "G = [0, 0, G3]^T", "derived G"):
        "the definition drops G2 = (M + m) g, upstream: the gravity of Eqs 13/18/20; "
        "G3 = m g L3 cos is Eq 20's typo",
    ("35", "second line (with d~1 = 0)", "first-order Taylor polynomial"):
        "g(x*) u* is counted twice: [g(x*) + grad g (x - x*)] u* already holds it, and "
        "g(x*) u* + g(x*)(u - u*) adds it again",
    ("35", "d~1 implied by the second line, at (x*, u*)", "0 (higher order)"):
        "with the printed second line, d~1 = F - (line 2) equals -g(x*) u* at (x*, u*): "
        "order 0, not a truncation of higher-order terms",
    ("37", "d~ = -A x* + f(x*) + g(x*) u* + d~1 (d~1 = 0)", "Taylor: T1 - A x - B u"):
        "inherits Eq 35: the true affine term is f(x*) + g(x*) u* - A x* - B u* (it lacks "
        "-B u*)",
    ("37 (text)", "f(x*) + g(x*) u* almost annihilated by -A x*", "derived (measured)"):
        "not small away from rest, and the true affine term (with -B u*) is the weight at "
        "hover, where the printed one is 0",
    ("38 (text)", "cites Eq 38", "-"):
        "Eq 38 cites itself for the linearisation error; Eq 37 (d~) is meant",
    ("4.1", "u* of Sec 4.1 (u* = u + du) vs u* of Eq 45 (u(t - Ts))", "Eq 45"):
        "one name for two inputs: the reference input of Eq 39 and the linearisation "
        "point's last sampled input",
    ("43", "L d~ = d3 - d2", "d1 - d2 - B u*"): "",
    ("4.3 (i)", "int d~'d~ dt < inf for the d~ of Eq 43", "derived (measured)"):
        "L d~ = d1 - d2 - B u* holds the feedforward (the weight at hover) for all time, so "
        "its energy is unbounded; the printed law u = -K e has no feedforward",
    ("4.3 (ii)", "[A, B] stabilizable", "derived at hover (measured)"):
        "holds at hover; not at u = 0 (free fall), which u = -K e commands at e = 0",
    ("49", "Riccati equation", "min-max of Eq 47"):
        "BB' coefficient 2/r; the min-max of Eq 47 (cost r u'u / 2, gain (1/r) B'P) gives "
        "1/r (Eq 49 is the Riccati of cost r u'u / 4, whose gain is (2/r) B'P)",
    ("48-49", "K = (1/r) B'P with P of Eq 49", "saddle gain of Eq 49's game (measured)"):
        "half the saddle gain of Eq 49's Riccati (the LQR gain of R = r/2): slower loop",
    ("49 vs Assumption 1", "Q positive semi-definite (text after Eq 49)",
     "Q positive definite (Assumption 1)"):
        "inconsistent assumptions; Omega_e and Barbalat need Q > 0",
    ("69 (text)", "Omega_e", "Eq 67"):
        "Eq 67 bounds 2 V(T) = e'Pe, not e'Qe: the set is {e | e'Pe <= 2 V(0) + rho^2 M_d}",
    ("71", "xhat^-(k+1)", "A xhat(k) + B u(k) (standard form)"):
        "propagates the true state x(k), which the filter does not have; xhat(k) is meant",
    ("71", "A(k) xhat + B(k) u as the prediction", "linearisation with its affine term (measured)"):
        "the Jacobians' A x + B u drops f(x*) + g(x*) u* - A x* - B u* (gravity at hover): "
        "the estimate drifts",
    ("5.2 (text)", "when theta = 0", "Eq 70"):
        "theta (the swing angle) written for theta-bar, the filter's gain",
    ("6 (text)", "5^6"): "5^6 = 15 625, not 15 635",
    ("6 (text)", "6.4 %"): "1000 / 15 625 is not 6.4 %",
    ("Table III", "9,9991"):
        "not a number in the table's format (decimal comma) and 1e4 times the column's "
        "other entries: a typo",
    ("6 (text)", "small r", "derived"):
        "with u = -K e (no feedforward) the sag shrinks with r but never vanishes on the "
        "derived model; the paper's printed model has no weight to sag under",
})

# --- Distinct errata (not rows): where, what, upstream causes --------------------------
# ``rows``: the equation labels whose disagreeing rows this erratum explains (own or
# inherited); ``upstream``: errata it inherits from; ``measured``: key of the measured
# consequence in the report, if any.
ERRATA = [
    dict(id="E1", section="2", where="Eq 13", what="gravity -(M + m) g; with y up it is +(M + m) g",
         upstream=[], rows=["13"]),
    dict(id="E2", section="2", where="Eq 18", what="-(M - m) g: wrong sign and M - m",
         upstream=[], rows=["18"]),
    dict(id="E3", section="2", where="Eq 14, text after it, Eqs 15-16",
         what="keeps m L3 thd (-xdot sin + ydot cos), which cancels, and removes it with the "
              "false constraint -xdot sin + ydot cos = 0", upstream=[],
         rows=["14", "14 (text)", "16"]),
    dict(id="E4", section="2", where="Eq 20 G and text after Eq 22 (G = [0, 0, G3])",
         what="G2 = (M + m) g missing (the printed model does not carry the weight) and "
              "G3 = m g L3 cos for sin", upstream=[], rows=["20", "22 (text)"],
         measured="consequences"),
    dict(id="E5", section="2", where="Eq 22 M11", what="(M L3 sin)^2 for (m L3 sin)^2; det M "
         "inherits it", upstream=[], rows=["22"]),
    dict(id="E6", section="2", where="Eq 22 M23", what="cos for sin (M23 != M32)", upstream=[],
         rows=["22"]),
    dict(id="E7", section="2", where="Eq 24 input matrix", what="1/det M applied twice",
         upstream=[], rows=["24", "30"]),
    dict(id="E8", section="2", where="Eq 26", what="g(x) called 6 x 1; it is 6 x 2", upstream=[],
         rows=["26"]),
    dict(id="E9", section="2", where="Sec 2.2, Eqs 28, 31",
         what="(x_R, y_R) is not a flat output; theta = atan(ydot/xdot) false; orders wrong",
         upstream=["E3"], rows=["2.2", "28", "31"]),
    dict(id="E10", section="2", where="text after Eq 14 (Sec 2.2)",
         what="sin(theta) = 0 'implies theta = 0' drops theta = pi", upstream=[],
         rows=["2.2 (text)"]),
    dict(id="E11", section="2", where="Eqs 23, 24 drift, 25 f, 72, 76, 79",
         what="inherit the printed G (no G2, cos) and the minors' typos",
         upstream=["E4", "E5", "E6"],
         rows=["23", "25", "72", "76", "79"]),
    dict(id="E12", section="3", where="Remark 1, Eq 35 (and Eqs 36-37)",
         what="g(x*) u* counted twice, so d~ lacks -B u*; 'almost annihilated by -A x*' is "
              "false", upstream=[], rows=["35", "37", "37 (text)"], measured="remark1"),
    dict(id="E13", section="4", where="text after Eq 38", what="cites Eq 38 itself (Eq 37 meant)",
         upstream=[], rows=["38 (text)"]),
    dict(id="E14", section="4", where="Sec 4.1 vs Eq 45", what="u* names two different inputs",
         upstream=[], rows=["4.1"]),
    dict(id="E15", section="4", where="Eq 43 / assumption (i) / Eq 48",
         what="the feedforward -B u* sits in d~, whose energy is then unbounded; the law "
              "u = -K e has no feedforward", upstream=["E12"], rows=["4.3 (i)", "4.3 (ii)"],
         measured="sag"),
    dict(id="E16", section="4", where="Eq 49 (= Eq 57)",
         what="2/r where the min-max of Eq 47 gives 1/r; K = (1/r) B'P is half the gain that "
              "goes with Eq 49", upstream=[], rows=["49", "48-49"], measured="gains"),
    dict(id="E17", section="4-5", where="text after Eq 49 vs Assumption 1",
         what="Q positive semi-definite vs positive definite", upstream=[],
         rows=["49 vs Assumption 1"]),
    dict(id="E18", section="5", where="Omega_e after Eq 69",
         what="e'Qe where Eq 67 bounds e'Pe", upstream=[], rows=["69 (text)"], measured="omega_e"),
    dict(id="E19", section="5", where="Eq 71 estimate update",
         what="propagates the true x(k) instead of xhat(k)", upstream=[], rows=["71"]),
    dict(id="E20", section="5", where="Eq 71 linear prediction",
         what="A(k) xhat + B(k) u drops the affine term of the linearisation", upstream=["E12"],
         rows=["71"], measured="hkf"),
    dict(id="E21", section="5", where="text after Eq 71", what="'theta = 0' for theta-bar = 0",
         upstream=[], rows=["5.2 (text)"]),
    dict(id="E22", section="6", where="Sec 6 text", what="5^6 = 15 635 (is 15 625)", upstream=[],
         rows=["6 (text)"]),
    dict(id="E23", section="6", where="Table III, test 6, xhat2", what="'9,9991'", upstream=[],
         rows=["Table III"]),
    dict(id="E24", section="6", where="Sec 6 text", what="small r 'eliminates' the tracking "
         "error: not with u = -K e on the derived model", upstream=["E15"], rows=["6 (text)"],
         measured="sag"),
    dict(id="E25", section="Appendix", where="dM11/dx5", what="-(M L3)^2 sin cos for "
         "-2 (m L3)^2 sin cos", upstream=[], rows=["App (partials)"]),
    dict(id="E26", section="Appendix", where="dM23/dx5, dG3/dx5",
         what="differentiate the true M23, G3, not the printed ones", upstream=["E4", "E6"],
         rows=["App (partials)"]),
    dict(id="E27", section="Appendix", where="Eq 74", what="dM11 C2 for dM21 C2", upstream=[],
         rows=["74"]),
    dict(id="E28", section="Appendix", where="Eq 75", what="-(m L3 sin x5) M13 lacks dx5/dx_i",
         upstream=[], rows=["75"]),
    dict(id="E29", section="Appendix", where="Eq 81", what="sign of dM13 C1", upstream=[],
         rows=["81"]),
    dict(id="E30", section="Appendix", where="Eqs 85, 87",
         what="differentiate M12, M32 where Eq 25 has M21, M23 (visible for Eq 87 because the "
              "printed M23 != M32)", upstream=["E6"], rows=["85", "87"]),
    dict(id="E31", section="Appendix", where="Eqs 73, 77, 80, 82-87 against the derived A",
         what="inherit the printed model and partials", upstream=["E11", "E25", "E26", "E27",
                                                                  "E28", "E29"],
         rows=["73", "77", "78", "80", "82", "83", "84", "86"]),
]
