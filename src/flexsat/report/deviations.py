"""Deviations from the paper: the single source of ``docs/deviations.md`` and of report.html's section.

Each entry is written for a reader with the paper open: *where* in the paper,
what the paper *says*, what flexsat *does* instead, and *why*. Three groups:

* :data:`INCONSISTENCIES`: the paper's internal inconsistencies (docs/deviations.md §12, items 1-28);
* :data:`IMPOSSIBLE_CLAIMS`: claims that are physically impossible or unsupported (docs/deviations.md §13, items 1-5);
* :data:`REPRODUCTION_CHOICES`: what the paper leaves open and the reproduction had to choose.

:func:`to_markdown` renders ``docs/deviations.md`` (a test checks the file matches);
:func:`to_html` renders the same content for the report. Edit the text here, then run
``flexsat reproduce --write-deviations docs/deviations.md``.
"""

from __future__ import annotations

import html
import re
from dataclasses import dataclass

__all__ = ["Deviation", "INCONSISTENCIES", "IMPOSSIBLE_CLAIMS", "REPRODUCTION_CHOICES", "IMPLEMENTATION_DECISIONS", "GROUPS", "to_markdown", "to_html"]


@dataclass(frozen=True)
class Deviation:
    """One departure from the paper.

    Attributes
    ----------
    ref : identifier (``"§12 #1"``, ``"§13 #2"``, ``"R3"``).
    title : one-line title.
    where : location in the paper (equation, section, table).
    paper : what the paper says or does.
    choice : what flexsat does.
    reason : why.
    """

    ref: str
    title: str
    where: str
    paper: str
    choice: str
    reason: str


def _d(ref, title, where, paper, choice, reason) -> Deviation:
    return Deviation(ref, title, where, paper, choice, reason)


INCONSISTENCIES: tuple[Deviation, ...] = (
    _d("§12 #1", "Hub equation: sign of the wheel gyroscopic term and the inertia multiplying ω̇", "Eq. (12)",
       "Writes −ω×h_w on the left-hand side and multiplies ω̇ by the total inertia I_s although u is the wheels' "
       "reaction torque.",
       "J_b ω̇ + δᵀη̈ + ω×(J_b ω + δᵀη̇ + h_w) = u + d with J_b = J_s − I_w and h_w the absolute wheel momentum "
       "(flexsat.dynamics.model).",
       "Follows from Ḣ_B + ω×H_B = d with H_B = J_b ω + δᵀη̇ + h_w (the PROPAT/Basilisk bookkeeping). With the "
       "paper's form total angular momentum is not conserved; with flexsat's it is conserved to 1e-12 (test T1)."),
    _d("§12 #2", "Wheel momentum", "Eq. (14)", "h_w = I_w ω, i.e. set by the body rate.",
       "h_w,i = I_w,i (ω_i + Ω_i), the absolute axial momentum; Ω is the speed relative to the hub.",
       "A wheel's momentum is set by its own spin; I_w ω alone is not a state."),
    _d("§12 #3", "Two different wheel/hub models", "Eq. (26) vs Eq. (12)",
       "Eq. (26) drops the flexible terms, and its motor term −I_w K_t T_m⁻¹(ω + Ω) uses the absolute speed and has "
       "no voltage input.",
       "One model: the hub, modal and wheel equations plus the DC-motor model of flexsat.dynamics.model (back-EMF and friction on the "
       "relative shaft speed Ω).",
       "Back-EMF and bearing friction depend on the shaft speed relative to the stator, which is fixed in the body."),
    _d("§12 #4", "Where I_s − δᵀδ appears", "Eq. (17)", "\"I_sp = I_s − δ′δ substituted into Eq. (12)\".",
       "M = J_b − δᵀδ appears only after η̈ is eliminated: ω̇ = M⁻¹[N(x) + u + d].",
       "This is the Hu / Di Gennaro benchmark form (J_mb = J − δᵀδ)."),
    _d("§12 #5", "Dimensions of δ and η", "§2-2 text", "δ \"∈ R^{3×n}\", η \"∈ R^{3×n}\".",
       "δ ∈ R^{N×3} (rows are modes, N = 3 by default), η ∈ R^N.",
       "The benchmark δ is 4×3 with rows = modes; the paper's Table 1 uses its first three rows."),
    _d("§12 #6", "Back-EMF constant ≠ torque constant", "§5 actuator data",
       "K_b = 0.0005, K_m = 0.2.",
       "K_b = K_m = 0.2 V·s/rad (SI); the paper's values stay available as the `paper_literal` option.",
       "An ideal DC machine in SI units has K_b = K_m; otherwise it creates or destroys energy."),
    _d("§12 #7", "Back-EMF written as the applied voltage", "Eq. (21)", "e_a = K_b dθ/dt.",
       "Deleted: the armature voltage e is the input of Eq. (20), which already contains K_b Ω.",
       "K_b dθ/dt is the back-EMF, not the applied voltage."),
    _d("§12 #8", "State vector and drift/input fields of the FBL", "Eqs. (42)–(43)",
       "f(x) mixes terms (η̈ inside f, u inside f, δ′η̇ outside the cross product), x omits η and η̇, and g uses I_s⁻¹.",
       "x = [σ, ω, η, η̇, h_w]; E(x) = L_f²h and D(x) = G(σ)M⁻¹ from the explicit ODE (flexsat.control.fbl).",
       "Obtained by eliminating η̈; checked by finite differences (ÿ = v to 1e-12 on the nominal model)."),
    _d("§12 #9", "Output y = σ + αh_w does not have relative degree 2", "Eqs. (44), (49)–(50), (59)–(62)",
       "Claims relative degree 2 for y = σ + αh_w.",
       "y = σ (α = 0); α ≠ 0 raises NotImplementedError. h_w is logged as a monitored output.",
       "ḣ_w = −u gives ẏ = G(σ)ω − αu, so the relative degree is 1 and the zero dynamics are unstable "
       "(positive rate feedback). The momentum objective is met anyway where physics allows (§13 #1)."),
    _d("§12 #10", "Error definition", "Eq. (53)", "\"e = ÿ − y\".", "e = y − y_ref with y_ref = 0.",
       "Typographical; the error must be the output's deviation from the reference."),
    _d("§12 #11", "Dimensions of the prediction matrices", "Eqs. (31)–(35)",
       "F is \"N_p×1\" and G is \"N_p×N_u\".",
       "F ∈ R^{6N_p}, Θ (the paper's G) ∈ R^{6N_p×3N_u}, block lower-Toeplitz.",
       "Three outputs and two states per output (MIMO stacking)."),
    _d("§12 #12", "Missing factor 2 in the gradient", "Eqs. (37)–(38)",
       "φ = 2(GᵀQG + R) but θ = GᵀQ(F − Y).",
       "H = 2(ΘᵀQ̄Θ + R̄) and f = 2ΘᵀQ̄(F − R_ref): both factors kept.",
       "With the paper's pair the unconstrained step is halved."),
    _d("§12 #13", "Lyapunov design and stability claim", "Eqs. (72)–(77)",
       "K from a Riccati equation with \"H\" in place of A, and also given K_e, K_ė; H as a 6th-order companion "
       "matrix; \"PᵀH + HP\"; V̇ with [1 0 0 0 0 0]ᵀ; asymptotic stability claimed with d ≠ 0.",
       "A_cl = A − B[K_e K_ė] on three decoupled double integrators; A_clᵀP_L + P_L A_cl = −I; "
       "V̇ = −zᵀz + 2zᵀP_L Bξ; only ultimate boundedness is claimed.",
       "The error system is three decoupled double integrators; with ξ ≠ 0 no asymptotic stability follows."),
    _d("§12 #14", "Wheel inertia", "Eq. (79), second of that number", "I_w = 10 kg·m² per wheel.",
       "Kept at 10 kg·m² for fidelity; 0.1 kg·m² is an option.",
       "Real wheels for this bus are ~0.05–0.2 kg·m²; with 0.1 kg·m² the paper-amplitude disturbance (S3b) would "
       "need ~4000 rad/s of wheel speed."),
    _d("§12 #15", "Active-set pseudocode", "Algorithm 1",
       "Working set, multipliers, loop, step and removal rule are all wrong (working set as min‖AΔu − b‖ ≤ ε, "
       "multipliers over all rows, a fixed loop over N_p, u* = u* + αu*).",
       "A primal active-set method with warm start (Nocedal & Wright Alg. 16.3), validated against quadprog/DAQP.",
       "The pseudocode as printed does not converge to the QP's solution."),
    _d("§12 #16", "Fault model written two ways", "§4 vs Eq. (27)", "u = E(u_c + ū) in §4, u = Eu_c + ū in Eq. (27).",
       "Eq. (27): u = E_f u_c + ū, applied at the motor-torque level.",
       "The standard loss-of-effectiveness-plus-bias model; keeps the wheel momentum bookkeeping exact."),
    _d("§12 #17", "ESO input gain", "§5-2", "b̄₀ = 0.001.",
       "b₀ = 1 on the ẏ channel (ẋ_E = v_eff + ξ); 0.001 is kept as `paper_literal`.",
       "0.001 fits no consistent channel: b₀ = 1 on ẏ; 1/J_ii ∈ [0.0029, 0.0053] on a rate/torque channel."),
    _d("§12 #18", "Which equation is layer 1", "Text at Eq. (56)", "\"in Eq. (42) the first layer is designed\".",
       "Eq. (56) is layer 1, Eq. (57) layer 2.", "Typographical."),
    _d("§12 #19", "Piezo law", "Eqs. (18)–(19)", "u_p = δ′Pη̇ with P = 0.3 I (uses the hub coupling δ).",
       "Collocated strain-rate feedback u_p = k_p δ_pᵀη̇ with k_p = 5·10⁻⁴; the paper's law is the `paper_literal` "
       "option.",
       "The paper's law is non-collocated with a non-symmetric damping; the collocated law is passive. P = 0.3 "
       "over-damps the modes to a 10⁴-s creep, k_p = 5·10⁻⁴ gives the ~20 s settling the tables print."),
    _d("§12 #20", "One symbol, two meanings", "§5", "P is both the piezo gain and the Lyapunov matrix.",
       "k_p (piezo gain) and P_L (Lyapunov matrix).", "Avoids the clash."),
    _d("§12 #21", "Modal data", "Table 1 vs §5",
       "Ω_f,1 = 0.76811 in one place, the benchmark's 0.7681 in another; damping ratios never given.",
       "Ω_f = [0.7681, 1.1038, 1.8733] rad/s, ξ = [0.0056, 0.0086, 0.0128].",
       "The Hu/Di Gennaro benchmark values, confirmed in a public implementation."),
    _d("§12 #22", "Source of the spacecraft data", "§5", "\"information of this flexible satellite is chosen from [31]\".",
       "The numbers are treated as the Hu/Di Gennaro benchmark.", "δ, J and Ω_f match that benchmark."),
    _d("§12 #23", "Cost function", "Eq. (30)", "Sum from j = N to N_p; R(Δu) not squared.",
       "j = 1..N_p and ΔvᵀRΔv.", "A quadratic cost needs the squared term; the lower limit is a typo."),
    _d("§12 #24", "\"Active set is superior to SQP\"", "§3-2", "Compares the active-set method with SQP.",
       "No claim made; flexsat solves a convex QP with an active-set method.",
       "A category error: SQP solves nonlinear programs through QP subproblems, often with an active-set solver."),
    _d("§12 #25", "Robustness attributed to FBL and to MPC", "§1, §6",
       "\"FBL … robust to uncertainty\"; \"LNMPC robust to unknown disturbances\".",
       "Robustness is attributed to the cascade ESO; Table 3 (ESO off vs on) shows the difference.",
       "FBL cancels nonlinearities only with the exact model, and a nominal MPC leaves an offset under a constant "
       "disturbance; the ESO (or an offset-free disturbance model) is what rejects it."),
    _d("§12 #26", "Tables contradict each other", "Tables 2–4",
       "The nominal case appears twice with 10× different vibration peaks (Table 2 no-fault η₁ = 0.045 vs Table 3 "
       "with-ESO 0.004, both 28 s); Table 3 without ESO vibrates less than with it; the text under Table 4 says the "
       "paper's vibrations are lower than [17]'s while the table shows [17]'s 60× lower and faster.",
       "The printed numbers are shown beside flexsat's (tagged (paper)), never used as targets; the acceptance "
       "checks are physical (time-optimal bound, torque limit, momentum ledger).",
       "A table that contradicts itself cannot be a quantitative target."),
    _d("§12 #27", "Asymmetric inertia of the ref[17] plant", "Eq. (79), first of that number",
       "J_ref17 has 15 above and 14.9 below the diagonal.", "(J₁₇ + J₁₇ᵀ)/2.", "Inertia tensors are symmetric."),
    _d("§12 #28", "Unspecified simulation settings", "§5",
       "The direction of the 30 % inertia uncertainty, the fault onset, ū, the initial conditions, t_s, N_p, L_a, "
       "the wheel limits, Δu_max and the simulation length are not given.",
       "All chosen and tagged [C] in the scenario files: J_true = 1.3 J_s, onset t_f = 0, ū = 0, (30°, −20°, 25°) "
       "from rest, t_s = 0.1 s, N_p = N_u = 10, L_a = 5 mH, Δu_max = 1 N·m per step, T = 100 s.",
       "The paper leaves them open; every one is a configuration value, not code."),
)

IMPOSSIBLE_CLAIMS: tuple[Deviation, ...] = (
    _d("§13 #1", "\"Bring the reaction wheels' angular momentum to zero after each manoeuvre\"",
       "§1 contributions, §5-1 text under Fig. 10, §6",
       "The hybrid controller stops the reaction wheels after the manoeuvre, under the Eq. (78) disturbance.",
       "Not attempted by a controller term. flexsat shows both sides: in S0 (d = 0, H_N(0) = 0) the wheels stop by "
       "themselves (extra figure: momentum decay to ~1e-9 N·m·s); in S3b (A_d = 2) the wheel momentum ends on the "
       "disturbance ledger C_BN ∫C_BNᵀd dt ≈ [400, 211, 211] N·m·s after 100 s (extra figure: momentum ledger).",
       "Total angular momentum changes only through external torque. At rest h_w = H_B = C_BN(H_N(0) + ∫C_BNᵀd dt). "
       "Eq. (78) has mean [2A_d, 0, 2A_d] N·m, so the wheels must absorb it; without magnetorquers or thrusters "
       "nothing can dump it. With d = 0 the claim is trivially true (conservation), otherwise impossible."),
    _d("§13 #2", "Attitude held under faults and the Eq. (78) disturbance", "Table 2 \"fault\" row, Figs. 4–10",
       "Settling 38/30/29 s with E = diag(0.6, 0.5, 0.4) and disturbance amplitude 2.",
       "Table 2 carries the paper-literal case as its own row (S3a, A_d = 2 with faults), labelled \"loss of "
       "attitude\"; the reproducible fault row uses A_d = 0.1 (S2). An extra figure plots d(t) against the faulted "
       "authority.",
       "|d|_max = [4.0, 2.83, 4.0] N·m exceeds the faulted authority E_f u_max = [3.0, 2.5, 2.0] N·m: axis 1 is "
       "short by 1 N·m from t = 0 and axis 3 for all t > 0. No controller or observer can hold attitude."),
    _d("§13 #3", "Disturbance realism", "Eq. (78), \"500 km orbit\"",
       "A disturbance of amplitude 2 N·m (increased \"to analyse robustness\").",
       "The feasible default is A_d = 0.1 (peak 0.2 N·m); A_d = 2 is kept in S3a/S3b.",
       "The gravity-gradient bound for this bus at 500 km is 1.5n²(I_max − I_min) ≈ 3·10⁻⁴ N·m: A_d = 2 is ~10⁴ "
       "times any LEO environmental torque on a 350 kg·m² spacecraft."),
    _d("§13 #4", "Asymptotic stability", "Text after Eq. (77)", "\"V ≻ 0 and V̇ ≤ 0 and the system is asymptotically "
       "stable\", with faults and disturbance present.",
       "Only ultimate boundedness is claimed; an extra figure plots V(z) along the run and marks the steps where the "
       "Lyapunov constraint was active.",
       "V̇ = −zᵀz + 2zᵀP_L Bξ is not sign-definite when ξ ≠ 0."),
    _d("§13 #5", "~20 s vibration settling", "Tables 2–4 vibration settling columns",
       "Modal settling of 11–32 s.",
       "Reached with the collocated piezo loop at k_p = 5·10⁻⁴ (piezo.k_p, docs/parameters.md).",
       "Natural damping alone settles in 930 / 421 / 167 s (2 %, 4/(ξΩ)); with the paper's P = 0.3 the piezo loop "
       "over-damps to a 10⁴-s creep."),
)

REPRODUCTION_CHOICES: tuple[Deviation, ...] = (
    _d("R1", "Which scenario feeds each table row", "Tables 2–4",
       "The rows are named, the runs behind them are not described.",
       "Table 2: \"No fault\" = S1 with ESO (J_true = 1.3 J_s, A_d = 0.1, no fault); \"Fault\" = S2 with ESO (the same "
       "plus E_f = diag(0.6, 0.5, 0.4)); an extra paper-literal row S3a (A_d = 2 with faults), marked not "
       "reproducible. Table 3: S2 with the ESO off vs on (the fault case, as the paper's §5-2 text describes the ESO "
       "acting under faults, disturbance and uncertainty). Table 4: S4 (J₁₇/δ₁₇ plant, faults, A_d = 0.1) with the "
       "hybrid controller vs the ref[17]-style baseline (reconstructed).",
       "These are the feasible analogues of the paper's cases (the built-in scenarios, `flexsat scenarios`); the paper-amplitude case is shown for what "
       "it is, a loss of attitude."),
    _d("R2", "Settling-time definition", "Tables 2–4", "Never defined.",
       "Last time |angle_i| (or |η_j|) is outside 2 % of its own peak; a signal still outside at the end is \"not "
       "settled (> T s)\" (inf in CSV). The 0.1° absolute band is reported beside it.",
       "The relative band is the common textbook rule; the absolute band is robust to small steady offsets."),
    _d("R3", "\"Max torque\"", "Tables 2–4", "5 N·m in every row, faults or not.",
       "The peak commanded |u_c,i| (which saturates at 5 N·m); the peak delivered torque is printed beside it "
       "(at most E_f u_max under faults).",
       "The paper's 5 N·m in the fault rows can only be the command: the faulty wheels cannot deliver 5 N·m."),
    _d("R4", "Time-optimal bound beside every row", "—", "Not in the paper.",
       "Each case carries the rigid bang-bang bound t_min = 2√(θ J_ii / u_i) per axis (truth inertia, delivered "
       "authority). The check is on the manoeuvre as a whole: the last axis to settle must not settle before the "
       "largest per-axis bound. The per-axis ratios are printed for information only.",
       "No controller can finish the slew faster. The bound does not hold angle by angle: θ̇ = ω₂ cos φ − ω₃ sin φ, "
       "so while φ ≠ 0 the axis-3 torque also drives θ, and θ can settle before its own single-axis time (in S1, "
       "11° of θ's 20° come from ω₃ in the first 8 s). The per-axis figure is itself a few per cent above the "
       "true three-axis optimum (docs/deviations.md R4: 13.8 s vs 13.4 s for S1), well below every reproduced settling."),
    _d("R5", "Initial conditions", "§5", "None given.",
       "3-2-1 Euler angles (30°, −20°, 25°) from rest: ω = 0, η = η̇ = 0, h_w = 0, i_a = 0; hence H_N(0) = 0.",
       "A 46° eigen-axis slew that saturates the wheels, as every printed row does (max torque 5)."),
    _d("R6", "Euler sequence and units", "Tables 2–4, Figs. 4, 12, 16", "Sequence and the units of η not stated.",
       "Euler 3-2-1 (C_BN = R₁(φ)R₂(θ)R₃(ψ)); η in the mass-normalised kg^1/2·m; piezo inputs in the paper's units.",
       "The most common aerospace sequence; the mass-normalised modal model of the benchmark."),
    _d("R7", "What the figures compare", "Figs. 4–22",
       "\"All figures are categorised into two different states\"; Figs. 4–10 describe the fault case, 11–15 the "
       "ESO study, 16–22 the comparison with [17].",
       "Figs. 4–10 overlay no fault (S1) and fault (S2); Figs. 11–15 overlay ESO off and on (S2); Figs. 16–22 "
       "overlay the hybrid and the ref[17]-style baseline (reconstructed) on S4.",
       "The reading that makes each figure group match its table."),
    _d("R8", "\"Flexible satellite angular momentum\"", "Figs. 7, 14, 19", "Which momentum is plotted is not said.",
       "Body-frame momentum split into the wheels' G h_w and the rest of the spacecraft J_b ω + δᵀη̇ (their sum is "
       "H_B = C_BN H_N).",
       "Shows both where the momentum goes during the slew and what the wheels hold at rest."),
    _d("R9", "The ref[17] controller", "§5-3, Table 4, Figs. 16–22",
       "Compared against ref [17] (Khodaverdian & Malekzadeh 2023), whose text was not accessible.",
       "A reconstruction from the paper's description: kinematic MPC outer loop + fixed-time sliding-mode inner "
       "loop (flexsat.control.baseline_smc), labelled \"ref[17]-style baseline (reconstructed)\" everywhere; Ω, ξ and δ_p of the J₁₇ "
       "plant reuse the benchmark values.",
       "Presenting it as a reproduction of [17] would be false; its gains are [C] choices."),
    _d("R10", "Actuator and rates", "§2 actuator model, §5", "Motor data only; no current loop, no rates.",
       "DC-motor wheels with a current loop (τ_c = 10 ms, e_max = 28 V) integrated by RK4 at 1 ms; FBL/ESO every "
       "10 ms, MPC every 0.1 s, T = 100 s. `--quick` uses the ideal actuator at 10 ms steps over the same 100 s.",
       "The electrical time constant is 3–5 ms; the quick mode is for CI and is labelled as such in the report."),
)


#: Decisions where the spec is silent (spec preamble: "decide as a careful GNC engineer would").
IMPLEMENTATION_DECISIONS: tuple[Deviation, ...] = (
    _d("I1", "Friction compensation under faults", "faults with the dc_motor actuator (flexsat.dynamics.model)",
       "Spec: with the fault at the motor-torque level the body sees ≈ E_f u_c + ū.",
       "τ_m = e_f K_m i − ū and the current loop compensates friction with b̂Ω, so the body receives exactly "
       "E_f u_c + ū + (b − e_f b̂) Ω; the tests check this exact form.",
       "A loss of motor effectiveness also scales the friction compensation the motor delivers; the residual is "
       "below 1e-3 N·m for |Ω| < 1 rad/s and is part of the mismatch the ESO sees."),
    _d("I2", "Plant-side command clip", "wheels.tau_max (flexsat.dynamics.model)",
       "u_c is saturated at ±u_max.",
       "Besides the controller's per-wheel saturation, the plant clips each wheel command at ±tau_max "
       "(wheels.tau_max; inf disables it).",
       "The limit is a property of the motor drive, so an open-loop input file cannot exceed it either."),
    _d("I3", "Stiff current loop and integrators", "sim.dt, sim.integrator (flexsat.sim)",
       "RK4 at 1 ms with dc_motor; solve_ivp acceptable.",
       "Scenario validation rejects RK4 steps above the stability limit 2.785/(R_a/L_a + 1/τ_c) (9.28 ms for the "
       "defaults) with the dc_motor actuator. The solve_ivp option uses LSODA; DOP853 is explicit and sits at its "
       "stability limit on the −300 1/s current pole, so it is not recommended with dc_motor.",
       "A silently unstable integration would look like a controller failure."),
    _d("I4", "Input files", "flexsat propagate",
       "—",
       "INPUTS.csv rows are held from their t to the next row's t; the first row must be at t = 0 and the last row "
       "is held to the end of the run; L1..3 and up1..3 are optional groups.",
       "An input table that starts later than 0 leaves the first interval undefined."),
    _d("I5", "Validation beyond the brief", "scenario files",
       "—",
       "Rejected with a one-line message naming the field: non-unit wheel axes (not normalised silently), "
       "|q| ≠ 1 quaternions, R ≤ 0 (the QP must be strictly convex), t_s not a multiple of dt_c, dt_c not a "
       "multiple of dt, |ū_i| ≥ tau_max (the controller could never cancel the bias), α ≠ 0 (flexsat.control.fbl).",
       "A misspelt or impossible setting silently ignored is the worst kind of bug in a simulation tool."),
    _d("I6", "MPC details the design leaves open", "flexsat.control.lmpc",
       "Frozen E_k and D_k; fallback chain; warm start from the shifted solution.",
       "The torque-box mapping and v_aux,sat use E_k + ξ̂ (what the inner law actually subtracts; equal to the "
       "spec with the ESO off); the initial MPC memory is v_{−1} = E(x₀); at a shadow switch v_prev = E⁺ + ξ̂⁺ + "
       "D⁺ u_prev; the Lyapunov row is normalised and relaxed by 1e-10 relative so that every QP backend treats the "
       "degenerate single-point feasible set alike; the warm-start active set is shifted one move with the "
       "solution. With more than three wheels the torque box acts on the minimum-norm allocation G⁺u and "
       "v_aux,sat is scaled uniformly into the box.",
       "Mapping with E_k alone would let the QP plan torques the inner law then clips."),
    _d("I7", "Cascade ESO gains", "paper §5-2 (β₁..β₄ = 10, 50, 50, 50), flexsat.control.eso",
       "β = 10/50/50/50 with α = δ = 0.1 and b₀ = 1 (spec); the paper claims robustness to the faults.",
       "Per-layer bandwidth parameterisation (Gao 2003): a critically damped double pole per layer at 1 rad/s "
       "(layer 1) and 30 rad/s (layer 2), i.e. β = 2, 0.1259, 60, 113.3 with the paper's α, δ and b₀ = 1 kept. The "
       "paper's gains remain available (`flexsat.control.eso.PAPER_BETA`, or `beta = [10, 50, 50, 50]` in [controller]).",
       "In the linear fal region the two layers form a type-2 disturbance observer; with b = b_true/b₀ < 1 two "
       "closed-loop poles lose damping inside the MPC's bandwidth (the unconstrained first move is ≈ a PD 4.6 e + "
       "7.1 ė). Sampled exactly as implemented (MPC 0.1 s, FBL/ESO forward Euler 10 ms, ZOH plant), the paper's "
       "gains are stable only for 0.546 < b < 2.98 (0.599–1.68 with the 3.3 ms current loop; unstable below 0.381 even "
       "in continuous time), while S2's axes sit at b = 0.44, 0.38, 0.30 (effectiveness / 1.3 inertia): a ±5 N·m "
       "limit cycle, which also made the QP take 22 iterations per step and the rate-row fallback 26 % of the steps. "
       "The new gains are stable for 0.074 < b < 6.6 (0.076–5.9 with the current loop); in simulation about 0.12 is "
       "the practical floor. Results: S2 settles in 28.5/24.9/25.3 s (0.1° band) with 2e-9° final error, against "
       "0.027° left without the ESO; a 20-case sweep (inertia 0.7–1.3, attitudes to 90°) passes 20/20, the paper's "
       "gains 8/20. Reproduce any margin with `flexsat.control.hybrid.small_signal_radius(config, b, "
       "actuator_tau=1/300)`. The ESO-off S2 row of the design prototype is reproduced to the digit with rate "
       "rows off (35.5/21.4/28.7 s, 0.015/0.010/0.020°); its ESO-on row is reproduced by none of the variants tried "
       "(E vs E + ξ̂ mapping, exact-ZOH ESO, ESO fed v, b₀ = 0.5, b₀ = 0.001)."),
    _d("I8", "The ref[17]-style baseline, made a competent competitor", "paper §5-3, Table 4; flexsat.control.baseline_smc",
       "docs/model.md §7 reconstruction: kinematic MPC (t_s = 0.1 s, N = 10, |ω_d| ≤ 0.05 rad/s) + fixed-time SMC "
       "(k₁ = k₂ = 0.5, a = 0.5, b = 1.5, k₃ = 0.5, ε = 0.01).",
       "Same structure and gains, plus: (1) an acceleration box in the kinematic MPC, each move changes the rate "
       "command by at most α_j t_s with α sized so that any acceleration in the box needs at most 25 % of the "
       "wheel torque on the NOMINAL inertia (`baseline.accel_margin = 0.25`); (2) outer loop at 0.5 s with "
       "N = 50 (25 s horizon, longer than the longest stop ω_max/α ≈ 21 s); (3) a first-order hold on the rate "
       "command, so the feedforward ω̇_d is the planned acceleration; (4) the previous command re-mapped every "
       "outer step, so a zero move is always feasible; (5) a boundary layer |s| < 1e-3 rad/s on sig^a. The "
       "spec-literal design remains as `flexsat.control.baseline_smc.spec_literal_baseline()`.",
       "Literally, the outer loop asks for rates the faulted wheels need ~13 s to reach, reverses before the inner "
       "loop catches up and never settles in S4 (15.4° left at 100 s); |s|^0.5 has infinite gain at 0 and chatters "
       "at ±0.35–0.9 N·m at rest. Retuned, S4 settles in 39.3/21.2/37.9 s (0.1° band; paper's ref[17]: 35/35/38) "
       "with 0.005° final error and no chatter, and a 40-case sweep (inertia 0.7–1.3, 20–90° slews, both actuators) "
       "passes. The 25 % margin is a fixed worst-case design (0.4 effectiveness / 1.3 inertia = 0.31), not knowledge "
       "of the fault; its price is that the baseline is no faster without faults. It has no integral action, hence "
       "the 0.005° residual."),
    _d("I9", "Every error of a scenario file at once", "scenario files, docs/parameters.md",
       "—",
       "Each parameter declares its shape, unit, allowed values, description and provenance once (params.py); "
       "the loader, the validator, `flexsat config dump` and docs/parameters.md are derived from the "
       "declarations. A file's structural errors (unknown keys, wrong TOML types) are all reported together; "
       "its values are checked once the structure is sound, again all together, one line per error. A "
       "cross-field rule (SPD inertia, M positive definite, axes unit and spanning, timing multiples, RK4 "
       "stability) is skipped when a field it reads is already wrong, so one bad J_s gives one error, not three. "
       "One set of tolerances (params.AXIS_NORM_TOL = 1e-9, SYMMETRY_RTOL, SPAN_SV_MIN, MULTIPLE_RTOL) is used "
       "by the validator, the plant and the controllers. wheels.tau_max = inf means no limit in the plant (open-loop "
       "runs with controller.kind = \"none\"); the closed-loop controllers size their torque box from a finite "
       "limit, so validation refuses inf with them.",
       "Values checked against a misspelt section would raise false alarms; fixing a file one error per run "
       "took five rounds for one added mode."),
    _d("I10", "Tests that hold on any x86-64 CPU and BLAS", "tests/conftest.py",
       "—",
       "Bit equality is asserted only where the same code path runs twice (determinism, resume, one worker vs "
       "N, save/load). Two code paths (compiled vs reference loop, row supports vs dense, warm vs cold start, "
       "backend vs backend) agree to 1e-10 (one evaluation) or 1e-9 (a closed-loop run) of the signal's scale "
       "and in iteration counts within one. The warm-start property (a warm start never needs more iterations "
       "than a cold one) is asserted as at most one more, on at most 1 % of the recorded QPs. The built-in "
       "controllers compute their set-up matrices with one BLAS thread whatever the caller's pool.",
       "A rounding tie-break between two constraint rows can flip on another CPU (AVX-512 or not) or BLAS "
       "thread count, which changed an iteration count by one and a closed loop by 1e-16 relative on an AMD EPYC."),
    _d("I11", "First run", "flexsat warmup",
       "—",
       "numba compiles the kernels on first use into its cache; the CLI prints one notice on stderr when a "
       "compilation actually starts (numba's compile event), not before a command that fails on its input. "
       "The time it announces is the measured CPU time of a full cold compile on a 2-core machine. "
       "`make setup` runs `flexsat warmup`; `--jobs > 1` on a cold cache compiles once in the parent first.",
       "Half a minute of silence looks like a hang; a notice before a one-line input error would hide it."),
    _d("I12", "Result contract", "SimResult, flexsat simulate / propagate",
       "—",
       "A run carries success, status and message: \"ok\", \"nonfinite\" (the state became NaN or inf) or "
       "\"diverged\" (the hub turned more than 0.5 rad in one RK4 step, |ω|·dt > 0.5: the fixed step no longer "
       "resolves the motion). `flexsat simulate` exits 1 on a run that did not succeed. simulate and propagate "
       "write one schema, from one table of signal names and units (flexsat.signals), with the units in the "
       "Parquet field metadata and DataFrame.attrs; MPC statuses are strings and the branch metrics are numbered "
       "by the branch they count. One rule builds the truth plant for both: the piezo loop runs when "
       "controller.piezo is true, whatever controller.kind is (before, simulate switched it off for "
       "kind = \"none\" and propagate did not).",
       "A diverged run that returns a shorter array looks like a success; two schemas for one state made "
       "simulate and propagate outputs impossible to compare. The piezo loop is an analog loop of the plant, "
       "independent of the attitude controller."),
    _d("I13", "Certified QP verdicts", "flexsat.qp.active_set",
       "Active-set pseudocode (Algorithm 1) with no termination test beyond the multipliers' signs.",
       "Before returning \"optimal\", the solver checks primal feasibility, λ ≥ 0, complementarity and "
       "stationarity at tol_kkt = 1e-9 scaled to the row norms and ‖x‖; \"infeasible\" comes with a checked Farkas "
       "certificate. A verdict that fails its check is returned as \"inaccurate\" (the MPC falls back as for "
       "infeasible); a warm start ending max_iterations or inaccurate is re-solved cold, so a warm start never "
       "changes a certified verdict. The Gram-Schmidt step of the working-set factorisation re-orthogonalises "
       "when a first pass leaves ‖Qᵀw‖ > 1e-13‖w‖, and the working set can never exceed n rows.",
       "On long, ill-conditioned warm starts the orthogonality loss compounded, the rank test stopped working, "
       "dependent rows filled the working set and the dual phase wrote past its arrays (heap corruption). The "
       "extra pass changes the S4 baseline row of Table 4 by 4e-13 relative, beyond its printed digits."),
    _d("I14", "Resource and stability limits of a scenario", "scenario files",
       "—",
       "Validation refuses a scenario whose step counts (t_final over dt, dt_c or dt_log) are not finite or "
       "exceed 2^53, whose estimated memory exceeds a budget (25 % of physical memory by default, "
       "FLEXSAT_MEMORY_BUDGET_GIB overrides; the estimate counts three copies of the log, 600 bytes per MPC "
       "record and the dense MPC matrices, a deliberate over-estimate), or whose RK4 step is unstable on a "
       "fast pole of the truth plant: each flexible mode with its truth scaling and its coupling to the hub, "
       "the piezo strain-rate loop at its linear gain, and the DC-motor current loop. The test is the exact "
       "RK4 region |R(λ dt)| ≤ 1 (2.785 on the real axis, 2.828 on the imaginary axis), and the message gives "
       "the largest stable step. The linear model leaves out saturation and gyroscopic terms; the "
       "\"diverged\" status stays as the backstop.",
       "An absurd horizon or duration allocated tens of GB before failing; an unstable step produced a "
       "diverged run that was reported with finite-looking metrics."),
    _d("I15", "Campaign processes and damaged folders", "flexsat campaign",
       "—",
       "On Linux the worker pool starts with spawn and every worker asks the kernel to kill it when the "
       "campaign process dies (PR_SET_PDEATHSIG); a watcher thread in each worker covers other platforms "
       "between compiled calls. --resume moves unreadable parts to parts/damaged/ and reruns their runs, and "
       "rebuilds a damaged provenance.json only after the intact parts are checked against the campaign file "
       "(variants, seed, and the dispersed values of each part's first run). provenance.json records the host "
       "name and absolute paths by default (--no-host-info or FLEXSAT_NO_HOST_INFO=1 leaves them out).",
       "After kill -9 the forkserver, the resource tracker and the workers stayed alive for minutes; a "
       "truncated provenance.json blocked --resume without naming the file."),
    _d("I16", "Tracking error and its MRP set", "flexsat.guidance.tracking, control/fbl.py, control/baseline_smc.py",
       "Regulates σ_BN to zero only.",
       "Every controller regulates the tracking error of Basilisk's attTrackingError: σ_BR = σ_BN ⊖ σ_RN in the "
       "set |σ_BR| ≤ 1, ω_BR = ω_BN − C_BN ω_RN, with the reference's feed-forward. The FBL output is y = σ_BR "
       "and its second derivative uses the B-frame derivative of ω_RN_B (dω_RN_B − ω_BN × ω_RN_B). "
       "Measurement.switched means that σ_BR changed set, detected by the sign of the quaternion product of "
       "consecutive errors ((1−|a|²)(1−|b|²) + 4a·b < 0). The baseline's ω_max bounds the rate relative to the "
       "reference. With the default reference (regulate) the guidance work is skipped and the arithmetic is "
       "today's, bit for bit.",
       "A user flies a commanded attitude, not only a return to the origin; Basilisk's convention is the one "
       "GNC engineers know, and the reproduction is unchanged."),
    _d("I17", "The minimum-time figure: a reference time and a true lower bound", "flexsat.metrics, docs/guidance.md",
       "Quotes a per-axis time-optimal settling time.",
       "The per-axis bang-bang time of earlier releases is kept under its honest name, a per-axis reference time "
       "(the reproduction tables keep their old label and numbers). The lower bound of a rest-to-rest slew of "
       "angle Θ is T ≥ 2 √(Θ J_min / (|u|_max + d_max)), with the truth J_min, the largest body torque the "
       "faulted wheel box can produce and a bound on the disturbance; for S2 it is 13.1 s, below the 17.8 s "
       "solved minimum time.",
       "A per-axis time is no bound for a coupled three-axis slew: S1's θ settles at 0.74 times it."),
    _d("I18", "Planned slews", "flexsat.guidance.slew, [reference]",
       "—",
       "A planned slew is a rest-to-rest eigen-axis profile sized from nominal data only: the torque box projected "
       "on the axis with authority_margin = 0.25 of the nominal per-wheel box (with +30 % inertia and a wheel at "
       "0.4 effectiveness about 20 % of the delivered box is left for feedback), a rate limit and an optional "
       "wheel-momentum capacity min_i I_w,i Omega_max of the wheels (inf while wheels.Omega_max = inf). A slew "
       "starts from initial.attitude and assumes rest and zero system momentum. A schedule flies each change of "
       "target as a planned slew (transition = \"step\" is available); a slew that overruns the next time is a "
       "configuration error. Shaping (ZV, ZVD, multi-mode by convolution) is optional. Vibration counts as "
       "settled when the modal energy stays below (2 %)² of its peak, the 2 % of eta_settle.",
       "A step command saturates the wheels and excites the modes; the controller cannot know the faults, so the "
       "plan keeps a margin instead."),
    _d("I19", "Your own controller", "flexsat.control.plugin, docs/controllers.md",
       "—",
       "Only ControlOutput.tau_cmd is required. A missing u_c is logged as −G_nom τ_cmd with the nominal axes "
       "(what the controller asked for; u_delivered is what it got); u_c_raw as u_c; v, v_eff and ξ̂ as NaN "
       "(they do not apply). controller.kind = \"python\" imports entry = \"module:Name\" (or an entry point of "
       "the group flexsat.controllers) and builds it with Name.from_scenario(scenario, **options) if present, "
       "else Name(scenario, **options); a campaign builds it once in the parent to fail early, then each worker "
       "imports it by name. The nominal-only rule is documented, not enforced: the controller receives the "
       "scenario, as the built-ins do. Outputs of user controllers are checked every period; the built-ins "
       "only on the first.",
       "A GNC engineer's own law runs in the same loop, campaign and comparison as the built-ins, with a "
       "one-line error when it is wrong."),
    _d("I20", "Comparison and quick look", "flexsat compare, flexsat plot, SimResult.plot",
       "—",
       "Differences are each run minus the first; anything involving NaN or inf − inf is shown as n/a and a "
       "settling time never reached as \"not settled\". Effort ∫|u|² dt and wheel energy ∫P dt are trapezoidal "
       "integrals over the logged samples. --controller replaces controller.kind of scenario inputs only. "
       "SimResult.plot and _repr_html_ import flexsat.report.quicklook lazily: the one sanctioned upward "
       "import, checked by the architecture test.",
       "Runs compared in one command, and a figure of a run from the run itself."),
    _d("I21", "Navigation", "flexsat.navigation, [sensors], [navigation]",
       "The controller sees the noise-free state, modal coordinates included.",
       "With navigation.mode = \"estimated\" the controller sees only estimates: a multiplicative EKF "
       "(attitude and gyro bias; Markley and Crassidis, Joseph update) and a Kalman filter on the nominal modal "
       "model driven by the commanded torque and the strain sensors. The gyro integrates the true rotation "
       "between its samples (the first sample is the instantaneous rate); bias instability is a first-order "
       "Gauss-Markov process that the MEKF treats as extra rate random walk 2σ²/τ; the MEKF starts from the "
       "first star-tracker sample with its noise as covariance (no outage at t = 0 when estimating); a "
       "delayed star-tracker sample is compared with the estimate turned back by ω̂ × latency; the modal model "
       "is linearised at rest with the nominal piezo loop; the filters do not estimate scale factor, "
       "misalignment or quantisation; the wheel momentum handed to the controller comes from the tachometers, "
       "ω̂ and the nominal wheel inertia. Each sensor's noise stream is "
       "SeedSequence(sensors.seed, spawn_key=(crc32(\"sensor:\" + name),)). The modal observer also estimates "
       "the mismatch between the torque that excites the modes and the commanded one (faults, inertia error, "
       "disturbances) as a first-order Gauss-Markov state (navigation.torque_mismatch_sigma 1 N m, "
       "torque_mismatch_tau 10 s): in the faulty S2 loop its mean NIS is 2.9 (15 without it, 55 during the "
       "saturated slew); on a plant without mismatch it is slightly conservative (modal NEES 5.6 for 6).",
       "Results without sensor noise, delay and estimation error are not credible; no spacecraft measures η."),
    _d("I22", "Wheel layouts and config dump", "wheels.layout, flexsat config dump",
       "—",
       "wheels.layout = custom | pyramid | orthogonal | orthogonal_skew computes the axes at load time (unit norm "
       "to 1e-15); the pyramid angle is the cant from body z (default 54.7356 deg, G Gᵀ = 4/3 I), the convention "
       "of allocation.pyramid_axes; explicit axes that differ from the layout's are refused. config dump writes a "
       "unit on every number (\"dimensionless\" included) and keeps the comments of the scenario file and its "
       "base chain, with the project's own writer (lossless, and tomlkit would only add a dependency).",
       "A 4-wheel pyramid no longer has to be typed as unit vectors to 1e-9; a dumped file says what its numbers "
       "are."),
    _d("I23", "Wheel limits, environment and momentum dumping", "flexsat.environment, control/momentum.py, docs/momentum.md",
       "Claims the wheel momentum is brought back to zero; the wheels have no speed limit and no external torque "
       "can remove momentum.",
       "Wheels: a speed limit with Basilisk's gate (a torque that would spin a wheel past Omega_max is zeroed), "
       "decided once per RK4 step as Basilisk decides it per update (solve_ivp refuses a finite Omega_max); "
       "Coulomb, Stribeck and viscous friction with Basilisk's per-wheel flag (the Stribeck law while a wheel "
       "spins up from near rest, the Coulomb law from its first slow-down until it is back near rest; the flag is "
       "plant state, switched at every RK4 stage, so solve_ivp refuses Stribeck friction); wheel imbalance "
       "(wheels.imbalance = jitter_simple) as Basilisk's JitterSimple: the hub torque r_WB_B × U_s Ω² w2 + "
       "U_d Ω² w2 is external (counted by the ledger, not momentum-conserving) and the static-imbalance force "
       "itself is dropped (no hub translation); the wheel angles are appended after the ledger only when it is "
       "on, and a zero w2Hat0_B row takes Basilisk's rwFactory axis. Environment: circular or Keplerian orbit, gravity gradient with the "
       "undeformed truth J_s, centred or tilted dipole or IGRF (ppigrf) with a uniform Earth rotation; orbit "
       "position and field are evaluated exactly every 1 s and in between as cubic Hermite interpolants at every "
       "RK4 stage (fourth order), the attitude-dependent parts at every stage. Dumping: m = k (Δh × B)/|B|² with Δh = G I_w Ω − h_target, so the "
       "torque m × B = −k Δh⊥ removes momentum (B × Δh with k > 0 would pump it up); the flight field model is "
       "the environment's dipole on a known orbit, rotated with the measured attitude. The momentum ledger "
       "counts every external torque. Eq. 78 stays the default disturbance; the long scenarios replace it with "
       "the environment plus a constant 8.8e-5 N m standing for solar pressure and use dt_c = t_s = 0.1 s "
       "with ESO bandwidths 1 and 3 rad/s. simulate warns when the voltage or speed limit held for 1 % of a "
       "run (plain S2 touches the voltage limit in 0.5 % of its samples).",
       "Eq. 78 at A_d = 2 (about 2.8 N m) is three orders of magnitude above what 50 A m² rods can produce "
       "(about 2e-3 N m): that case cannot be dumped, and S2_Ad2_rods shows it."),
    _d("I24", "The authority-aware hybrid (controller.variant = \"robust\", the default)", "control/lmpc.py, control/hybrid.py",
       "The LMPC predicts with the nominal model over a 1 s horizon and plans from the held virtual input.",
       "The MPC regulates a braking-shaped error z_s = [e_s; ė] with e_s,i = sign(e_i) min(|e_i|, w_i / κ), "
       "w_i = (1 + |e|²) √(2 α_i atan|e_i|), κ = k_e / k_ė of the unconstrained first move (0.6485 for the "
       "paper's weights). The unconstrained MPC stops accelerating where ė = −κ e_s, so its cruise rate is the MRP "
       "image of the eigen-axis braking curve θ̇ = √(2 a_i θ) and it starts braking where a deceleration a_i = 4 α_i "
       "stops the slew at the target. α_i = margin τ_i (M⁻¹)_ii / 4 from nominal data only, τ_i the largest body "
       "torque about axis i inside the wheel box, authority_margin = 0.25 (the worst paper_faults axis keeps "
       "0.4/1.3 of the nominal authority, so braking needs at most about 81 % of the delivered box and the ESO "
       "covers the rest). Near the target e_s = e and the loop is the paper's. The cost, the Lyapunov row and V "
       "see z_s; horizon, box rows and QP size are unchanged. Anti-windup: the MPC plans from the realised "
       "v_eff + ξ̂ of the last inner update instead of the held v. The stated and tested Lyapunov property is "
       "on the truth trajectory: V_s(t_k) − min_{j≤k} V_s(t_j) ≤ 1e-5 V_s(0). An online estimate of the "
       "effective gain, a worst-case box and a longer horizon were not needed. The paper-literal LMPC stays "
       "as variant = \"paper\", which the shipped paper scenarios S0..S4 (and the scenarios based on them) "
       "select, so the reproduction is unchanged.",
       "With the nominal model the paper-literal MPC credits itself with about twice the real deceleration "
       "under 0.6 faults and +30 % inertia and brakes too late; its 1 s horizon cannot see a 20 s braking arc. "
       "It succeeded in 96.0 % of paper_faults, 62 % of paper_faults_s4 and 77 % of robustness_wide; the "
       "robust variant in 100 %, 99.7 % and 100 %."),
    _d("I25", "Work per run and interrupted runs", "config.py (rule work_budget), sim.py, cli/simulate_cmd.py",
       "—",
       "Validation refuses a run of more than a work budget of RK4 steps, t_final / dt ≤ 1e9 by default "
       "($FLEXSAT_MAX_RK4_STEPS overrides it; about 25 min at the 1.5 µs a step that S2_dump takes, one orbit "
       "of 5.7e6 steps in 8.4 s), after the memory budget (I14); every controller update, MPC step and log "
       "sample comes with at least one RK4 step. The memory refusal names its largest part: the log, the MPC "
       "records or the MPC matrices. Ctrl-C (SIGINT) stops a run at the next period boundary: the built-in "
       "hybrid's compiled periods return to Python about every 50 ms (the number of periods per call adapts; "
       "the result does not depend on it, bit for bit), simulate raises flexsat.errors.Interrupted (a "
       "KeyboardInterrupt) carrying the partial result (status \"interrupted\"), and flexsat simulate saves it "
       "marked partial and exits with 130. A second Ctrl-C, or one inside a user controller's call, raises at "
       "once.",
       "t_final = dt_log = 1e9 passed config check and ran for hours as one compiled call that ignored Ctrl-C "
       "(and then ended in an internal error)."),
    _d("I26", "What a run reports: the step response, the reference time, one orbit, dispersions by path",
       "flexsat.metrics, flexsat.report.quicklook, flexsat.campaign.dispersions, [environment.orbit]",
       "—",
       "The per-axis reference time t_min_* is the bang-bang time of the rotation from the initial attitude to "
       "the run's target (the final target of inertial, slew and schedule references; the reference at t = 0 of "
       "spin, nadir and hill; the origin when regulating, as before). The step response of a manoeuvre follows "
       "python-control's step_info for a rotation: rise_time is the time the principal angle of the error to "
       "the final target takes to fall from 90 % to 10 % of its initial value; overshoot_pct the largest, over "
       "the axes whose initial 3-2-1 error is at least 1 % of the largest, excursion past the target against "
       "that initial error; both NaN without a step (below 1e-6 deg). time_*_limit is frac_*_limit times the "
       "logged duration. The run has one orbit, [environment.orbit], which the environment torques and the "
       "nadir / hill frames read (circular; argument of latitude argp_deg + f0_deg); the wheels' momentum "
       "capacity is min_i I_w,i Omega_max, which the slew planner reads. A dispersion may name any numeric "
       "scenario field by path (a scalar, an element [i] or a whole array), with the distributions of the named "
       "kinds or a discrete choice (numbers, or rows for a whole array); field-path dispersions apply after the "
       "named kinds, in file order.",
       "A reference time to the origin is 0 for a slew from the identity; two orbits in one scenario can "
       "disagree; a fixed list of dispersion names cannot reach a parameter such as one mode's damping."),
    _d("I27", "A user controller that fails", "sim.py, control/plugin.py, docs/controllers.md",
       "—",
       "Every call of a user controller's reset and update is guarded: an exception (SystemExit included), an "
       "output that is not a ControlOutput of the right shapes, a non-finite wheel command (inf too: the torque "
       "limit would hide it) or a call past its time limit ($FLEXSAT_CONTROLLER_TIMEOUT_S, default 60 s per "
       "call, through SIGALRM in the main thread; not in Dask's worker threads) stops the run with a failed "
       "result whose message names the entry, the method and the time (status \"controller_error\", or "
       "\"nonfinite\" with bad_signal taucmdN); flexsat simulate exits with 1. The built-in controllers are not "
       "guarded (their failure is a bug in flexsat).",
       "An exception in update was reported as an internal error of flexsat, SystemExit(0) ended simulate "
       "with exit 0 and no result, and an inf command gave a successful run."),
    _d("I28", "Trusted and untrusted files", "errors.py, config.py, control/plugin.py, docs/security.md",
       "—",
       "Scenario and campaign files are trusted by default: controller.kind = \"python\" imports and runs the "
       "module its entry names, in flexsat config check too. $FLEXSAT_UNTRUSTED=1 (flexsat --untrusted) refuses "
       "it, and campaign --run-fn, before anything is imported; everything else a file can ask for is data "
       "(docs/security.md).",
       "Nothing said that a scenario file can run code."),
    _d("I29", "Requirements, falsification and rare-failure estimates",
       "flexsat.verification, campaign/spec.py, the shipped campaigns, docs/verification.md",
       "Reports settling times and errors of single runs; no requirement language, no margin, no worst-case search "
       "or failure probability.",
       "Requirements are STL formulas evaluated with the standard discrete-time robustness on the log grid "
       "(windows cut at the end of the log; a sample within 1e-9 s of a bound inside it); met is decided by the "
       "Boolean semantics, so a value exactly on its threshold is met with margin 0, as the old success test had "
       "it. The shipped campaigns' success criteria became requirements with the same numbers and the same verdict "
       "run by run; the settling criterion stays the metric `settle_time <= 60` (margin in s) rather than "
       "`always[60, end] (euler_error_deg <= 0.1)`, whose verdict differs from the metric's by one sample when the "
       "grid time nearest 60 s rounds above 60. The torque requirement's margin is about 1e-9 tau_max for any "
       "controller that saturates its command, so it is `falsify = false` (reported, part of success, not "
       "searched). The search works in the unit cube of the dispersions' draws (inverse CDFs of the same laws, so "
       "uniform points are the campaign's cases); its default optimiser is Bayesian optimisation (scikit-learn's "
       "Gaussian process), CMA-ES is the alternative; a batch is evaluated on the campaign executors and put back "
       "in order, so a seed and a batch size give the same search on any executor. The minimal counterexample is "
       "greedy over whole dispersions. Rare failures: importance sampling with a defensive mixture (alpha = 0.2) "
       "of truncated normals around the counterexamples, three stages, a normal interval.",
       "A margin in seconds says how late a run settled, the form the campaign results were already discussed in; "
       "the torque margin would pin the search's objective at zero; the cube makes every searched point admissible "
       "and the nominal density uniform, which the importance weights need."),
    _d("I30", "Standard controllers (kind = \"pd\", \"lqr\")", "control/standard.py, params.py ([standard]), docs/analysis.md §3",
       "—",
       "The PD/PID is Basilisk mrpFeedback's law restated in flexsat's sign convention with per-axis gains `K`, "
       "`P` (Basilisk: a scalar `K`, a matrix `[P]`), the gyroscopic term `omega x (J_b omega + G h_w)` from the "
       "measured absolute wheel momenta, and an integral term `-sat(K_i z)`, `z = int K sigma_BR dt` (Basilisk's "
       "`z` also carries `J delta_omega`; its dimensions do not close with `P K_i z`). The LQR is a discrete-time "
       "LQR at `dt_c` on the nominal flexible model at rest with the modal coordinates measured. Both allocate "
       "with `standard.allocation = \"scale\"` by default (the torque direction kept under saturation).",
       "Per-axis gains let one rule (`K_i = 4 J_ii omega_c^2`) give the same bandwidth on every axis of an unequal "
       "inertia; the measurement of `eta` is the flexsat contract (docs/model.md §0), which the LQR uses to damp "
       "the modes through the wheels."),
    _d("I31", "Linear analysis, margins and tuning",
       "analysis/linear.py, analysis/loops.py, analysis/margins.py, control/tuning.py, docs/analysis.md",
       "—",
       "The plant is linearised analytically at rest (environment, imbalance and Stribeck friction refused); loops "
       "are analysed on the subspace of zero conserved momentum, loop-at-a-time, the hybrid lifted to `t_s` and "
       "broken at the MPC's virtual input; margins are python-control's `stability_margins` on the loop's FRD over "
       "a fixed grid (4000 log points + 1500 per mode band) because its polynomial method is ill-conditioned for "
       "these loops; a phase-stabilised mode's margin is the phase distance to -180 deg where `|L| >= 1` in its "
       "band. Tuning: bandwidth by the separation, torque and momentum rules; the hybrid's MPC weights by "
       "bisection on its small-signal loop and a search of the fast-pair factor against the scenario's rules. "
       "`tuning.mode = \"auto\"` (default) leaves the hybrid's printed gains, so S0..S4 are unchanged.",
       "The issue asks for margins and tuning from the user's spacecraft; these are the choices that make the "
       "numbers reproducible and the paper's scenarios untouched."),
    _d("I32", "Wheel FDIR (fdir.enabled, off by default)",
       "dynamics/model.py (`WheelFaultModel`), dynamics/plant.py, control/fdir.py, control/hybrid.py, fused.py, sim.py, "
       "docs/fdir.md",
       "— (the paper's faults are one effectiveness and bias per wheel from one onset; no detection or recovery).",
       "Per-wheel faults with their own windows (`[wheel_faults]`, seven kinds) as a plant feature sub-model with "
       "the flight software's power switch (an off wheel has no motor torque, its friction stays). The FDIR step "
       "runs after the controller's update in every inner period: per-wheel residuals of the measured axial "
       "momentum rate (tachometer and gyro) against the nominal current loop's torque, a two-sided CUSUM per wheel "
       "with the drift from `min_fault` and the threshold from `false_alarms_per_hour` by Siegmund's "
       "approximation, isolation of the wheel whose test fires, then that wheel off and the command re-allocated "
       "by `pinv(G_m) G` for the set `m` of wheels still on (scaled down as a whole above `tau_max`), after every "
       "isolation while the wheels on span 3-D (else the event `no_spare` and the wheel kept in use). The "
       "controller is told through its allocation inverses (`allocation_inverses()`; the built-in hybrid: its "
       "allocation's and its MPC's `G^+`): the FDIR step writes `pinv(G_m)` into them, so the MPC's torque box "
       "becomes `|pinv(G_m) v|_inf <= tau_max`, the minimum-norm allocation of the wheels on inside their limits "
       "(a polytope inside their zonotope; not an axis-aligned box, which would throw away authority). The braking "
       "authority of the robust variant (I24) stays that of the full set (scaling it to the remaining set settled "
       "the runaway case 3 s later). The LMPC has no momentum constraint "
       "(the paper's MPC constrains torque and rate), so the reduced momentum capacity (`I_w Omega_max` through "
       "`pinv(G_m)`, per axis) is reported, not constrained. The residual is the innovation of a scalar Kalman "
       "filter of each wheel's axial momentum (the tachometer noise `R` of `sensors.tachometer` on estimates, 0 on "
       "the truth, where it is the measured minus the nominal torque), so the CUSUM sees white standardised "
       "residuals on noisy tachometers; its steady response to a torque error `f` is `f / sigma_residual` at any "
       "noise, reached after about `1 / K` periods. Each wheel's effectiveness is estimated online (least squares "
       "of measured on expected motor torque, forgetting `effectiveness_window`, gated at `effectiveness_gate`); "
       "isolation by it (`min_effectiveness`) is off by default.",
       "Recovery at the command level works for any controller (the compiled-controller protocol) and the "
       "allocation inverses hand the reduced set to the MPC without rebuilding its QP (its box rows are written "
       "from `G^+` at every step); with it the issue's runaway case settles (0.0000 deg after 60 s against 18.09 "
       "deg). A Kalman innovation keeps the false-alarm design of the CUSUM (white, unit variance in health) where "
       "differencing noisy tachometers would not (14 N m of noise for 0.01 rad/s over 10 ms; 0 false alarms in "
       "1000 noisy runs). The effectiveness estimate is off as an isolation test by default: in `wheel_fdir` it "
       "would have isolated 2 of the 14 losses the CUSUM missed (sized exactly), none of which cost a "
       "requirement, and the other 12 never commanded the wheel enough to be seen (docs/fdir.md §4)."),
    _d("I33", "Sensor FDIR (sensor_fdir.enabled, off by default)",
       "navigation/sensor_faults.py, navigation/sensor_fdir.py, navigation/navigator.py, params.py "
       "([sensor_faults], [sensor_fdir]), docs/fdir.md §6",
       "— (the paper's controller measures the truth; no sensor failures).",
       "Sensor faults on the truth side per unit (gyro axis dead, bias jump, stuck; star tracker frozen, blinded; "
       "strain channel dead) with their own windows, applied to the healthy samples. The flight software's tests "
       "run in the navigation step: a variance (stale-output) test per gyro axis and strain channel and a stale "
       "test of the star tracker (lower chi-square tails: a healthy sensor's noise can never vanish), a "
       "gyro-against-star-tracker increment test per axis over a moving window of star-tracker samples (upper "
       "chi-square tail) and a star-tracker timeout; each gets a tenth of `false_alarms_per_hour`. An excluded "
       "gyro axis is replaced by a momentum-exchange rate prediction from the tachometers and the nominal inertia, "
       "the axis's MEKF bias state taking that model's error with `rate_model_sigma` as its random walk; an excluded "
       "star tracker gives gyro-only propagation; a dead strain channel's variance is inflated 1e12 times in the "
       "modal observer. A blinded star tracker (no data) is reported and used again when its samples return; a "
       "frozen one stays excluded.",
       "One star tracker and one three-axis gyro have no redundancy to vote with: the faults are isolated by their "
       "signatures (an output without noise, a residual along one gyro axis), which is what the stated tests can "
       "do; a fault that keeps the noise (a star tracker with a bias, a gyro with a scale-factor jump) would be "
       "blamed on a gyro axis or missed (docs/fdir.md §6)."),
)

GROUPS = (
    ("Inconsistencies in the paper", INCONSISTENCIES),
    ("Physically impossible or unsupported claims", IMPOSSIBLE_CLAIMS),
    ("Choices the reproduction had to make", REPRODUCTION_CHOICES),
    ("Implementation decisions where the paper is silent", IMPLEMENTATION_DECISIONS),
)

_INTRO = (
    "Where flexsat departs from Salehipour, Malekzadeh and Mortazavi, \"Hybrid Fault-Tolerant Controller Based "
    "Nonlinear Model Predictive Control For a Flexible Satellite\", and why. Written for a reader with the paper "
    "open: each entry gives the place in the paper, what the paper says, what flexsat does and the reason. The "
    "derivations are in the docstrings of the flexsat modules the entries name; docs/parameters.md lists every "
    "parameter and docs/conventions.md the frames and signs."
)


def to_markdown() -> str:
    """The full Markdown text of ``docs/deviations.md``."""
    out = ["# Deviations from the paper", "",
           "<!-- generated from src/flexsat/report/deviations.py by "
           "`flexsat reproduce --write-deviations docs/deviations.md`; edit there -->", "", _INTRO, ""]
    for title, items in GROUPS:
        out += [f"## {title}", ""]
        for d in items:
            out += [f"### {d.ref}: {d.title}", "",
                    f"- **Where:** {d.where}",
                    f"- **Paper:** {d.paper}",
                    f"- **flexsat:** {d.choice}",
                    f"- **Why:** {d.reason}", ""]
    return "\n".join(out).rstrip() + "\n"


def _inline(s: str) -> str:
    return re.sub(r"`([^`]+)`", r"<code>\1</code>", html.escape(s, quote=False))


def to_html(*, heading_level: int = 2) -> str:
    """The same content as :func:`to_markdown`, as an HTML fragment (headings from ``heading_level``)."""
    h1, h2, h3 = (f"h{heading_level}", f"h{heading_level + 1}", f"h{heading_level + 2}")
    out = [f'<section id="deviations"><{h1}>Deviations from the paper</{h1}>', f"<p>{_inline(_INTRO)}</p>"]
    for title, items in GROUPS:
        out.append(f"<{h2}>{_inline(title)}</{h2}>")
        for d in items:
            slug = re.sub(r"[^a-z0-9]+", "-", d.ref.lower()).strip("-")
            out.append(
                f'<div class="dev" id="dev-{slug}"><{h3}>{_inline(d.ref)}: {_inline(d.title)}</{h3}><dl>'
                f"<dt>Where</dt><dd>{_inline(d.where)}</dd><dt>Paper</dt><dd>{_inline(d.paper)}</dd>"
                f"<dt>flexsat</dt><dd>{_inline(d.choice)}</dd><dt>Why</dt><dd>{_inline(d.reason)}</dd></dl></div>"
            )
    out.append("</section>")
    return "\n".join(out)
