// Test bench of nn_array: the paper's DDR as behavioural memory, a query source and a result
// sink that read and write the files the C++ model wrote (cpp/lidarnn/hw/array_model.cpp,
// write_array_vectors) in the current directory. Results go to got.txt in expect.txt's format;
// the caller compares the two files (bit for bit: ids, distances, counts, cycles).
`timescale 1ns / 1ps
`default_nettype none
module tb_array;
  parameter integer ROWS = 20, LANES = 10, BASES = 5, AB = 16, QFD = 8, RFD = 8;
  parameter integer MAX_CYCLES = 100000000;
  localparam integer BW = BASES <= 1 ? 1 : $clog2(BASES);
  localparam integer KW = 36 + BW + AB;
  localparam integer SPAN = 1 << AB;

  reg clk = 1'b0, rst = 1'b1;
  reg [63:0] cfg [0:6+BASES-1];
  reg [127:0] query_mem [0:SPAN-1];   // {pos 16, qid 16, z, y, x} as the model writes it
  reg [63:0] cycle = 64'd0;
  reg [31:0] next_q = 32'd0, got = 32'd0;
  integer fd, nq, period;

  wire q_ready, r_valid;
  wire [AB-1:0] st_pos;
  wire [ROWS*LANES*AB-1:0] mem_addr;
  wire [ROWS*LANES*(AB+96)-1:0] mem_data;
  wire [BASES*AB-1:0] st_data, cfg_n;
  wire [(AB+3)+KW+AB-1:0] r_data;
  wire q_valid = next_q < nq;
  wire [127:0] q_w = query_mem[next_q[AB-1:0]];
  wire [2*AB+95:0] q_data = {q_w[112 +: AB], q_w[96 +: AB], q_w[95:0]};
  wire r_ready = !(period > 0 && (cycle % period) == period - 1);

  tb_memory #(.ROWS(ROWS), .LANES(LANES), .BASES(BASES), .AB(AB)) u_mem (
    .mem_addr(mem_addr), .mem_data(mem_data), .st_pos(st_pos), .st_data(st_data));
  genvar b;
  generate
    for (b = 0; b < BASES; b = b + 1) begin : g_cfg
      assign cfg_n[b * AB +: AB] = cfg[6 + b][AB-1:0];
    end
  endgenerate

`ifdef GATE
  // gate level: the yosys netlist of nn_array, parameters fixed at synthesis
  nn_array dut (
    .clk(clk), .rst(rst),
    .cfg_nnt_en(cfg[0][0]), .cfg_nnt_mm2(cfg[1][35:0]), .cfg_lookahead(cfg[2][AB-1:0]),
    .cfg_max_n(cfg[3][AB-1:0]), .cfg_n(cfg_n),
    .q_valid(q_valid), .q_ready(q_ready), .q_data(q_data),
    .st_pos(st_pos), .st_data(st_data), .mem_addr(mem_addr), .mem_data(mem_data),
    .r_valid(r_valid), .r_ready(r_ready), .r_data(r_data));

`else
  nn_array #(.ROWS(ROWS), .LANES(LANES), .BASES(BASES), .AB(AB), .QFIFO_DEPTH(QFD),
             .RFIFO_DEPTH(RFD)) dut (
    .clk(clk), .rst(rst),
    .cfg_nnt_en(cfg[0][0]), .cfg_nnt_mm2(cfg[1][35:0]), .cfg_lookahead(cfg[2][AB-1:0]),
    .cfg_max_n(cfg[3][AB-1:0]), .cfg_n(cfg_n),
    .q_valid(q_valid), .q_ready(q_ready), .q_data(q_data),
    .st_pos(st_pos), .st_data(st_data), .mem_addr(mem_addr), .mem_data(mem_data),
    .r_valid(r_valid), .r_ready(r_ready), .r_data(r_data));

`endif
  wire [AB-1:0] res_qid = r_data[AB-1:0];
  wire [KW-1:0] res_key = r_data[AB +: KW];
  wire [AB+2:0] res_comps = r_data[AB + KW +: AB + 3];

  initial begin
    $readmemh("cfg.hex", cfg);
    nq = cfg[5][31:0];
    period = cfg[4][31:0];
    if (nq > 0) $readmemh("query.hex", query_mem, 0, nq - 1);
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
      if (q_valid && q_ready) next_q <= next_q + 1;
      if (r_valid && r_ready) begin
        $fwrite(fd, "%0d %0d %0d %0d %0d %0d %0d\n", res_qid, res_key != {KW{1'b1}},
                res_key[KW-1 -: 36], res_key[AB +: BW], res_key[AB-1:0], res_comps, cycle);
        got <= got + 1;
        if (got + 1 == nq) begin
          $fclose(fd);
          $display("tb_array: %0d results, %0d cycles", nq, cycle + 1);
          $finish;
        end
      end
      cycle <= cycle + 1;
      if (cycle > MAX_CYCLES) begin
        $display("tb_array: TIMEOUT after %0d cycles, %0d of %0d results", cycle, got, nq);
        $fclose(fd);
        $finish;
      end
    end
  end
endmodule
`default_nettype wire
