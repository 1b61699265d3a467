// Test bench of lidarnn_top (converter -> transform -> array), end to end: the paper's DDR as behavioural memory, a query source and a result
// sink that read and write the files the C++ model wrote (cpp/lidarnn/hw/array_model.cpp,
// write_array_vectors) in the current directory. Results go to got.txt in expect.txt's format;
// the caller compares the two files (bit for bit: ids, distances, counts, cycles).
`timescale 1ns / 1ps
`default_nettype none
module tb_top;
  parameter integer ROWS = 20, LANES = 10, BASES = 5, AB = 16, QFD = 8, RFD = 8;
  parameter integer MAX_CYCLES = 100000000;
  localparam integer BW = BASES <= 1 ? 1 : $clog2(BASES);
  localparam integer KW = 36 + BW + AB;
  localparam integer SPAN = 1 << AB;

  reg clk = 1'b0, rst = 1'b1;
  reg [63:0] cfg [0:6+BASES-1];
  reg [75:0] slot_mem [0:SPAN-1];
  reg [31:0] counts [0:1];
  reg [31:0] pose_mem [0:11];
  reg [63:0] cycle = 64'd0;
  reg [31:0] next_q = 32'd0, got = 32'd0;
  integer fd, nq, period;

  wire in_ready, r_valid;
  wire [AB-1:0] st_pos;
  wire [ROWS*LANES*AB-1:0] mem_addr;
  wire [ROWS*LANES*(AB+96)-1:0] mem_data;
  wire [BASES*AB-1:0] st_data, cfg_n;
  wire [(AB+3)+KW+AB-1:0] r_data;
  integer nslots;
  wire in_valid = next_q < nslots;
  wire [72:0] in_data = slot_mem[next_q[AB-1:0]][72:0];
  wire [9*32-1:0] pose_r = {pose_mem[8], pose_mem[7], pose_mem[6], pose_mem[5], pose_mem[4],
                            pose_mem[3], pose_mem[2], pose_mem[1], pose_mem[0]};
  wire [3*32-1:0] pose_t = {pose_mem[11], pose_mem[10], pose_mem[9]};
  wire r_ready = !(period > 0 && (cycle % period) == period - 1);

  tb_memory #(.ROWS(ROWS), .LANES(LANES), .BASES(BASES), .AB(AB)) u_mem (
    .mem_addr(mem_addr), .mem_data(mem_data), .st_pos(st_pos), .st_data(st_data));
  genvar b;
  generate
    for (b = 0; b < BASES; b = b + 1) begin : g_cfg
      assign cfg_n[b * AB +: AB] = cfg[6 + b][AB-1:0];
    end
  endgenerate

  lidarnn_top #(.ROWS(ROWS), .LANES(LANES), .BASES(BASES), .AB(AB), .QFIFO_DEPTH(QFD),
                .RFIFO_DEPTH(RFD)) dut (
    .clk(clk), .rst(rst),
    .cfg_nnt_en(cfg[0][0]), .cfg_nnt_mm2(cfg[1][35:0]), .cfg_lookahead(cfg[2][AB-1:0]),
    .cfg_max_n(cfg[3][AB-1:0]), .cfg_n(cfg_n), .pose_r(pose_r), .pose_t(pose_t),
    .in_valid(in_valid), .in_ready(in_ready), .in_data(in_data),
    .st_pos(st_pos), .st_data(st_data), .mem_addr(mem_addr), .mem_data(mem_data),
    .r_valid(r_valid), .r_ready(r_ready), .r_data(r_data));

  wire [AB-1:0] res_qid = r_data[AB-1:0];
  wire [KW-1:0] res_key = r_data[AB +: KW];
  wire [AB+2:0] res_comps = r_data[AB + KW +: AB + 3];

  initial begin
    $readmemh("cfg.hex", cfg);
    $readmemh("count.hex", counts);
    $readmemh("pose.hex", pose_mem);
    nslots = counts[0];
    nq = counts[1];
    period = cfg[4][31:0];
    if (nslots > 0) $readmemh("slots.hex", slot_mem, 0, nslots - 1);
    fd = $fopen("got.txt", "w");
    if (nq == 0) begin
      $fclose(fd);
      $finish;
    end
    repeat (3) @(posedge clk);
    @(negedge clk) rst = 1'b0;
  end
  always #5 clk = !clk;

  always @(posedge clk) begin
    if (!rst) begin
      if (in_valid && in_ready) next_q <= next_q + 1;
      if (r_valid && r_ready) begin
        $fwrite(fd, "%0d %0d %0d %0d %0d %0d %0d\n", res_qid, res_key != {KW{1'b1}},
                res_key[KW-1 -: 36], res_key[AB +: BW], res_key[AB-1:0], res_comps, cycle);
        got <= got + 1;
        if (got + 1 == nq) begin
          $fclose(fd);
          $display("tb_top: %0d results, %0d cycles", nq, cycle + 1);
          $finish;
        end
      end
      cycle <= cycle + 1;
      if (cycle > MAX_CYCLES) begin
        $display("tb_top: TIMEOUT after %0d cycles, %0d of %0d results", cycle, got, nq);
        $fclose(fd);
        $finish;
      end
    end
  end
endmodule
`default_nettype wire
