// One row of the i x k array (paper Fig. 4): one query, LANES squared-distance units. Lane l
// serves base l / R (R = LANES / BASES), so each cycle computes R rounds of the round-robin walk
// over all bases. The register banks and their order are those of the C++ model
// (cpp/lidarnn/hw/array_model.cpp), which the tests hold this module to bit for bit:
//   A issue | S1 sat_diff | S2 squares | S3 dx2+dy2 | S4 +dz2 | S5 d<=NNT | S6 end_round update
//   | S7 mask + key | T1..T4 minimum tree | best, computations
// No bank holds more than one carry chain (adder or comparator) in series.
`default_nettype none
module nn_row #(
  parameter integer LANES = 10,
  parameter integer BASES = 5,
  parameter integer AB = 16,   // address / cell / query id bits
  parameter integer BW = 3     // base index bits
) (
  input  wire                     clk,
  input  wire                     rst,
  // configuration, registered by nn_array (static during a frame)
  input  wire                     cfg_nnt_en,
  input  wire [35:0]              cfg_nnt_mm2,
  input  wire [AB:0]              cfg_lp1,        // lookahead + 1
  input  wire [AB-1:0]            cfg_max_n,      // points of the largest base
  input  wire [LANES*AB-1:0]      cfg_nmr,        // per lane: max(n_b - r, 0)
  input  wire [LANES*(AB+2)-1:0]  cfg_negn_r,     // per lane: r - n_b (signed)
  input  wire [BASES*(AB+2)-1:0]  cfg_negn_R,     // per base: R - n_b (signed)
  // dispatch
  input  wire                     ld,
  input  wire [AB-1:0]            ld_qid,
  input  wire [95:0]              ld_xyz,         // {z, y, x}, s32 mm
  input  wire [BASES*AB-1:0]      ld_start,       // first stored point at/after the position
  // memory (test bench): address from bank A, data {cell, z, y, x} in the same cycle
  output wire [LANES*AB-1:0]      mem_addr,
  input  wire [LANES*(AB+96)-1:0] mem_data,
  // status and result
  output wire                     idle,
  output wire                     done,
  input  wire                     grant,
  output wire [AB-1:0]            res_qid,
  output wire [36+BW+AB-1:0]      res_key,        // {sq_dist_mm2, base, cell}; all ones: none
  output wire [AB+2:0]            res_comps
);
  localparam integer R = LANES / BASES;
  localparam integer RW = AB + 1;                 // rounds
  localparam integer KW = 36 + BW + AB;
  localparam integer CW = AB + 3;
  localparam integer TL = 16;                     // tree leaves: 4 levels
  localparam [1:0] S_IDLE = 2'd0, S_RUN = 2'd1, S_DRAIN = 2'd2, S_DONE = 2'd3;
  localparam [KW-1:0] KEY_NONE = {KW{1'b1}};
  localparam integer RI = R;
  localparam [RW-1:0] R_RW = RI[RW-1:0];

  generate
    if (LANES % BASES != 0) begin : bad_lanes
      nn_param_check_failed_lanes_must_be_a_multiple_of_bases u_fail ();
    end
    if (LANES > TL) begin : bad_tree
      nn_param_check_failed_lanes_must_be_at_most_16 u_fail ();
    end
    if ((1 << BW) < BASES) begin : bad_bw
      nn_param_check_failed_base_bits_too_small u_fail ();
    end
  endgenerate

  reg [1:0] state;
  reg [AB-1:0] qid;
  reg signed [31:0] qx, qy, qz;
  reg [RW-1:0] t0, end_round;
  reg [BASES*AB-1:0] j;
  reg hit;
  reg [KW-1:0] best;
  reg [CW-1:0] comps;

  assign idle = state == S_IDLE;
  assign done = state == S_DONE;
  assign res_qid = qid;
  assign res_key = best;
  assign res_comps = comps;

  // ---- bank A: issue ----
  reg a_grp, a_tok;
  reg [LANES*AB-1:0] a_addr;
  reg [LANES-1:0] a_lv;
  reg [R*RW-1:0] a_rd;
  assign mem_addr = a_addr;
  wire can_issue = (t0 < end_round) && (t0 < {1'b0, cfg_max_n});
  wire [LANES*AB-1:0] n_addr;
  wire [LANES-1:0] n_lv;
  wire [BASES*AB-1:0] n_j;
  wire [R*RW-1:0] n_rd;
  genvar l, b, r;
  generate
    for (l = 0; l < LANES; l = l + 1) begin : g_issue
      // addr = (j_b + r) mod n_b with one subtraction, both candidates in parallel
      wire [AB-1:0] jb = j[(l / R) * AB +: AB];
      localparam integer LRI = l % R;
      wire [AB-1:0] a1 = jb + LRI[AB-1:0];  // wraps at 2^AB, as the model's address mask
      wire signed [AB+1:0] a2 = $signed({2'b00, jb}) + $signed(cfg_negn_r[l * (AB + 2) +: AB + 2]);
      assign n_addr[l * AB +: AB] = a2[AB+1] ? a1 : a2[AB-1:0];
      assign n_lv[l] = t0 < {1'b0, cfg_nmr[l * AB +: AB]};
    end
    for (b = 0; b < BASES; b = b + 1) begin : g_next
      wire [AB-1:0] jb = j[b * AB +: AB];
      wire [AB-1:0] a1 = jb + RI[AB-1:0];
      wire signed [AB+1:0] a2 = $signed({2'b00, jb}) + $signed(cfg_negn_R[b * (AB + 2) +: AB + 2]);
      assign n_j[b * AB +: AB] = a2[AB+1] ? a1 : a2[AB-1:0];
    end
    for (r = 0; r < R; r = r + 1) begin : g_rd
      localparam integer RVI = r;
      assign n_rd[r * RW +: RW] = t0 + RVI[RW-1:0];
    end
  endgenerate

  // ---- S1: saturated differences (s18, symmetric +-131071 mm) ----
  reg s1_grp, s1_tok;
  reg [LANES*18-1:0] s1_dx, s1_dy, s1_dz;
  reg [LANES*AB-1:0] s1_cell;
  reg [LANES-1:0] s1_lv;
  reg [R*RW-1:0] s1_rd;
  wire [LANES*18-1:0] n_dx, n_dy, n_dz;
  generate
    for (l = 0; l < LANES; l = l + 1) begin : g_diff
      wire [95:0] m = mem_data[l * (AB + 96) +: 96];
      nn_sat_diff u_x (.a(qx), .b(m[31:0]), .d(n_dx[l * 18 +: 18]));
      nn_sat_diff u_y (.a(qy), .b(m[63:32]), .d(n_dy[l * 18 +: 18]));
      nn_sat_diff u_z (.a(qz), .b(m[95:64]), .d(n_dz[l * 18 +: 18]));
    end
  endgenerate

  // ---- S2 squares, S3 dx2 + dy2, S4 + dz2 ----
  reg s2_grp, s2_tok, s3_grp, s3_tok, s4_grp, s4_tok;
  reg [LANES*34-1:0] s2_sx, s2_sy, s2_sz, s3_sz;
  reg [LANES*35-1:0] s3_sxy;
  reg [LANES*36-1:0] s4_d;
  reg [LANES*AB-1:0] s2_cell, s3_cell, s4_cell;
  reg [LANES-1:0] s2_lv, s3_lv, s4_lv;
  reg [R*RW-1:0] s2_rd, s3_rd, s4_rd;
  wire [LANES*34-1:0] n_sx, n_sy, n_sz;
  wire [LANES*35-1:0] n_sxy;
  wire [LANES*36-1:0] n_d;
  generate
    for (l = 0; l < LANES; l = l + 1) begin : g_sq
      wire signed [17:0] dx = s1_dx[l * 18 +: 18], dy = s1_dy[l * 18 +: 18], dz = s1_dz[l * 18 +: 18];
      /* verilator lint_off UNUSEDSIGNAL */
      wire signed [35:0] px = dx * dx, py = dy * dy, pz = dz * dz;  // |d| <= 131071: 34 bits
      /* verilator lint_on UNUSEDSIGNAL */
      assign n_sx[l * 34 +: 34] = px[33:0];
      assign n_sy[l * 34 +: 34] = py[33:0];
      assign n_sz[l * 34 +: 34] = pz[33:0];
      assign n_sxy[l * 35 +: 35] = {1'b0, s2_sx[l * 34 +: 34]} + {1'b0, s2_sy[l * 34 +: 34]};
      assign n_d[l * 36 +: 36] = {1'b0, s3_sxy[l * 35 +: 35]} + {2'b00, s3_sz[l * 34 +: 34]};
    end
  endgenerate

  // ---- S5 hit flags, S6 end_round ----
  reg s5_grp, s5_tok, s6_grp, s6_tok;
  reg [LANES*36-1:0] s5_d, s6_d;
  reg [LANES*AB-1:0] s5_cell, s6_cell;
  reg [LANES-1:0] s5_lv, s6_lv, s5_hl;
  reg [R*RW-1:0] s5_rd, s6_rd;
  wire [LANES-1:0] n_hl;
  generate
    for (l = 0; l < LANES; l = l + 1) begin : g_hit
      assign n_hl[l] = s4_lv[l] && cfg_nnt_en && (s4_d[l * 36 +: 36] <= cfg_nnt_mm2);
    end
  endgenerate
  // the first round (lowest r) of the group holding a hit, in any base
  reg [R-1:0] hit_r;
  reg [RW-1:0] hit_round;
  integer bi, ri;
  always @* begin
    hit_r = {R{1'b0}};
    for (ri = 0; ri < R; ri = ri + 1)
      for (bi = 0; bi < BASES; bi = bi + 1)
        hit_r[ri] = hit_r[ri] | s5_hl[bi * R + ri];
    hit_round = {RW{1'b0}};
    for (ri = R - 1; ri >= 0; ri = ri - 1)
      if (hit_r[ri]) hit_round = s5_rd[ri * RW +: RW];
  end

  // ---- S7 mask and key ----
  reg s7_grp, s7_tok;
  reg [LANES*KW-1:0] s7_key;
  reg [LANES-1:0] s7_in;
  wire [LANES*KW-1:0] n_key;
  wire [LANES-1:0] n_in;
  generate
    for (l = 0; l < LANES; l = l + 1) begin : g_mask
      localparam integer BI = l / R;
      localparam [BW-1:0] BIDX = BI[BW-1:0];
      assign n_in[l] = s6_lv[l] && (s6_rd[(l % R) * RW +: RW] < end_round);
      assign n_key[l * KW +: KW] = n_in[l] ? {s6_d[l * 36 +: 36], BIDX, s6_cell[l * AB +: AB]} : KEY_NONE;
    end
  endgenerate

  // ---- T1..T4: minimum tree, one comparator level per bank ----
  reg t1_grp, t1_tok, t2_grp, t2_tok, t3_grp, t3_tok, t4_grp, t4_tok;
  reg [8*KW-1:0] t1_key;
  reg [4*KW-1:0] t2_key;
  reg [2*KW-1:0] t3_key;
  reg [KW-1:0] t4_key;
  reg [11:0] t1_nib;   // lanes kept, counted per 4 lanes (LUT logic, no carry chain)
  reg [7:0] t2_pair;   // two 4-bit sums
  reg [4:0] t3_pc;     // lanes kept by the group; added to the count one bank later
  wire [TL*KW-1:0] leaves = {{(TL - LANES) * KW{1'b1}}, s7_key};
  wire [8*KW-1:0] n_t1;
  wire [4*KW-1:0] n_t2;
  wire [2*KW-1:0] n_t3;
  wire [KW-1:0] n_t4;
  generate
    for (l = 0; l < 8; l = l + 1) begin : g_t1
      wire [KW-1:0] u = leaves[(2 * l) * KW +: KW], v = leaves[(2 * l + 1) * KW +: KW];
      assign n_t1[l * KW +: KW] = v < u ? v : u;
    end
    for (l = 0; l < 4; l = l + 1) begin : g_t2
      wire [KW-1:0] u = t1_key[(2 * l) * KW +: KW], v = t1_key[(2 * l + 1) * KW +: KW];
      assign n_t2[l * KW +: KW] = v < u ? v : u;
    end
    for (l = 0; l < 2; l = l + 1) begin : g_t3
      wire [KW-1:0] u = t2_key[(2 * l) * KW +: KW], v = t2_key[(2 * l + 1) * KW +: KW];
      assign n_t3[l * KW +: KW] = v < u ? v : u;
    end
  endgenerate
  assign n_t4 = t3_key[KW +: KW] < t3_key[0 +: KW] ? t3_key[KW +: KW] : t3_key[0 +: KW];
  // popcount of the kept lanes, pipelined so that no bank holds two carry chains:
  // T1 four 4-lane counts (bit 1 of a 4-bit count is the parity of its pairs), T2 two sums,
  // T3 the total; computations += total at T3 -> T4, before the query's token passes T4
  wire [15:0] in16 = {{(TL - LANES){1'b0}}, s7_in};
  wire [11:0] n_nib;
  generate
    for (l = 0; l < 4; l = l + 1) begin : g_nib
      wire a = in16[4 * l], b4 = in16[4 * l + 1], c = in16[4 * l + 2], d = in16[4 * l + 3];
      assign n_nib[3 * l +: 3] = {a & b4 & c & d,
                                  (a & b4) ^ (a & c) ^ (a & d) ^ (b4 & c) ^ (b4 & d) ^ (c & d),
                                  a ^ b4 ^ c ^ d};
    end
  endgenerate

  always @(posedge clk) begin
    // data banks: no reset needed, every use is qualified by a reset grp/tok
    a_addr <= n_addr; a_lv <= n_lv; a_rd <= n_rd;
    s1_dx <= n_dx; s1_dy <= n_dy; s1_dz <= n_dz; s1_lv <= a_lv; s1_rd <= a_rd;
    s2_sx <= n_sx; s2_sy <= n_sy; s2_sz <= n_sz; s2_lv <= s1_lv; s2_rd <= s1_rd; s2_cell <= s1_cell;
    s3_sxy <= n_sxy; s3_sz <= s2_sz; s3_lv <= s2_lv; s3_rd <= s2_rd; s3_cell <= s2_cell;
    s4_d <= n_d; s4_lv <= s3_lv; s4_rd <= s3_rd; s4_cell <= s3_cell;
    s5_d <= s4_d; s5_lv <= s4_lv; s5_rd <= s4_rd; s5_cell <= s4_cell; s5_hl <= n_hl;
    s6_d <= s5_d; s6_lv <= s5_lv; s6_rd <= s5_rd; s6_cell <= s5_cell;
    s7_key <= n_key; s7_in <= n_in;
    t1_key <= n_t1; t1_nib <= n_nib;
    t2_pair <= {{1'b0, t1_nib[11:9]} + {1'b0, t1_nib[8:6]}, {1'b0, t1_nib[5:3]} + {1'b0, t1_nib[2:0]}};
    t3_pc <= {1'b0, t2_pair[7:4]} + {1'b0, t2_pair[3:0]};
    t2_key <= n_t2; t3_key <= n_t3; t4_key <= n_t4;
    if (rst) begin
      state <= S_IDLE;
      {a_grp, a_tok, s1_grp, s1_tok, s2_grp, s2_tok, s3_grp, s3_tok, s4_grp, s4_tok} <= 10'd0;
      {s5_grp, s5_tok, s6_grp, s6_tok, s7_grp, s7_tok} <= 6'd0;
      {t1_grp, t1_tok, t2_grp, t2_tok, t3_grp, t3_tok, t4_grp, t4_tok} <= 8'd0;
      hit <= 1'b0;
    end else begin
      {s1_grp, s1_tok} <= {a_grp, a_tok};
      {s2_grp, s2_tok} <= {s1_grp, s1_tok};
      {s3_grp, s3_tok} <= {s2_grp, s2_tok};
      {s4_grp, s4_tok} <= {s3_grp, s3_tok};
      {s5_grp, s5_tok} <= {s4_grp, s4_tok};
      {s6_grp, s6_tok} <= {s5_grp, s5_tok};
      {s7_grp, s7_tok} <= {s6_grp, s6_tok};
      {t1_grp, t1_tok} <= {s7_grp, s7_tok};
      {t2_grp, t2_tok} <= {t1_grp, t1_tok};
      {t3_grp, t3_tok} <= {t2_grp, t2_tok};
      {t4_grp, t4_tok} <= {t3_grp, t3_tok};
      if (s5_grp && !hit && (|hit_r)) begin
        hit <= 1'b1;
        end_round <= hit_round + cfg_lp1;
      end
      if (t3_grp) comps <= comps + {{(CW - 5){1'b0}}, t3_pc};
      if (t4_grp && t4_key < best) best <= t4_key;
      a_grp <= 1'b0;
      a_tok <= 1'b0;
      case (state)
        S_RUN:
          if (can_issue) begin
            a_grp <= 1'b1;
            t0 <= t0 + R_RW;
            j <= n_j;
          end else begin
            a_tok <= 1'b1;
            state <= S_DRAIN;
          end
        S_DRAIN: if (t4_tok) state <= S_DONE;
        S_DONE: if (grant) state <= S_IDLE;
        default:
          if (ld) begin  // S_IDLE: the pipeline is empty, so no update above conflicts
            state <= S_RUN;
            qid <= ld_qid;
            qx <= ld_xyz[31:0];
            qy <= ld_xyz[63:32];
            qz <= ld_xyz[95:64];
            t0 <= {RW{1'b0}};
            end_round <= {1'b0, cfg_max_n};
            j <= ld_start;
            hit <= 1'b0;
            best <= KEY_NONE;
            comps <= {CW{1'b0}};
          end
      endcase
    end
  end

  // cells ride along with the differences
  always @(posedge clk) begin : cell_bank
    integer k;
    for (k = 0; k < LANES; k = k + 1)
      s1_cell[k * AB +: AB] <= mem_data[k * (AB + 96) + 96 +: AB];
  end
endmodule

/* verilator lint_off DECLFILENAME */
// One coordinate difference as the distance unit sees it: a - b saturated to +-131071 mm
// (fixed::sat_diff). The saturation test reads the top bits (no second carry chain).
module nn_sat_diff (
  input  wire [31:0] a,
  input  wire [31:0] b,
  output wire [17:0] d
);
  wire [32:0] df = {a[31], a} - {b[31], b};
  wire hi_ones = &df[31:17], hi_zero = ~|df[31:17];
  wire pos_sat = !df[32] && !hi_zero;                              // > 131071
  wire neg_sat = df[32] && (!hi_ones || df[16:0] == 17'd0);        // < -131071
  assign d = pos_sat ? 18'sd131071 : neg_sat ? -18'sd131071 : df[17:0];
endmodule
/* verilator lint_on DECLFILENAME */
`default_nettype wire
