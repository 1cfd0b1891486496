# Fig. 14 for every learner: reproductions over each learner's velocity field (streamlines over
# 1.3x the demos' box). The PA uses the paper's generalisation setting v_bar = 5 (eq. 59).
name: fig14
protocol: paper
seeds: [0]
cases: [BendedLine, DoubleBendedLine, JShape_2, Leaf_1, Leaf_2, Snake]
artefacts: [summary, streamlines]
rows:
  - {label: PA (v_bar = 5), method: neum-ds, params: {rho: constant, v_bar: 5.0}}
  - {label: CLF-DM, method: clf-dm}
  - {label: tau-SEDS, method: tau-seds}
  - {label: CDSP, method: cdsp}
  - {label: SEDS, method: seds}
  - {label: FDM-DS, method: fdm-ds}
  - {label: ICNN-DS, method: icnn-ds}
  - {label: NILC-DS, method: nilc-ds}
  - {label: LPV-DS, method: lpv-ds}
  - {label: SDS-EF, method: sds-ef}
  - {label: SNDS, method: snds}
  - {label: PLYDS, method: plyds}
  - {label: BC (no guarantee), method: bc}
